/*
 * check.h - the whole test framework (nanopb habit): a check macro and two
 * counters; test_main.c prints "N passed, N failed" and sets the exit code.
 */
#ifndef COCONTOUR_CHECK_H
#define COCONTOUR_CHECK_H

#include <math.h>
#include <stdio.h>

extern unsigned long checks_passed, checks_failed;

#define CHECK_MSG(cond, ...)                                                                       \
    do {                                                                                           \
        if (cond) {                                                                                \
            checks_passed++;                                                                       \
        } else {                                                                                   \
            checks_failed++;                                                                       \
            fprintf(stderr, "%s:%d: check failed: %s: ", __FILE__, __LINE__, #cond);               \
            fprintf(stderr, __VA_ARGS__);                                                          \
            fputc('\n', stderr);                                                                   \
        }                                                                                          \
    } while (0)

#define CHECK(cond) CHECK_MSG(cond, "%s", "")
#define CHECK_EQ(a, b)                                                                             \
    CHECK_MSG((long long)(a) == (long long)(b), "%lld != %lld", (long long)(a), (long long)(b))
#define CHECK_NEAR(a, b, tol)                                                                      \
    CHECK_MSG(fabs((double)(a) - (double)(b)) <= (tol), "%.17g vs %.17g (tol %g)", (double)(a),    \
              (double)(b), (double)(tol))

/* The suites, run by test_main.c. */
void test_servo(void);
void test_proto(void);
void test_vectors(const char *path);
void test_node(void);
void test_limit(void);
void test_limits(void);
void test_drive(void);
void test_faults(void);
void test_watch(void);
void test_cli(void);
void test_port(void);
void test_od(const char *eds_path);
void test_pdo(void);

#endif /* COCONTOUR_CHECK_H */
