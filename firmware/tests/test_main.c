/*
 * test_main.c - runs every firmware unit test suite; needs no CAN bus.
 *
 *   firmware-tests [VECTORS [EDS]]    defaults proto/vectors.txt, and
 *                                     cocontour.eds beside VECTORS
 *
 * Prints failures on stderr as they happen and, at the end, exactly one
 * line "N passed, N failed" on stdout. Exit 0 only if nothing failed.
 */
#include <stdio.h>
#include <string.h>

#include "check.h"

unsigned long checks_passed = 0;
unsigned long checks_failed = 0;

int main(int argc, char *argv[])
{
    const char *vectors = argc > 1 ? argv[1] : "proto/vectors.txt";
    test_servo();
    test_proto();
    test_vectors(vectors);
    test_node();
    test_limit();
    test_limits();
    test_drive();
    test_faults();
    test_watch();
    test_cli();
    test_port();
    test_pdo();
    char eds[512];
    if (argc > 2) {
        (void)snprintf(eds, sizeof(eds), "%s", argv[2]);
    } else {
        const char *slash = strrchr(vectors, '/');
        const int dir = slash ? (int)(slash - vectors + 1) : 0;
        (void)snprintf(eds, sizeof(eds), "%.*scocontour.eds", dir, vectors);
    }
    test_od(eds);
    printf("%lu passed, %lu failed\n", checks_passed, checks_failed);
    return checks_failed == 0 ? 0 : 1;
}
