/*
 * replay_main.c - a main() for fuzz_node.c without libFuzzer, so any
 * compiler (and the ASan build of firmware-asan-test) can run the harness
 * and its invariants over saved inputs: the seeds, and the inputs that
 * once broke something (firmware/fuzz/regressions/).
 *
 *   fuzz-replay FILE|DIR ...    prints "fuzz-replay: N passed, 0 failed"
 *
 * A broken invariant aborts, naming it (the input is the file being read).
 */
#define _POSIX_C_SOURCE 200809L

#include <dirent.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

#define INPUT_MAX (1u << 20)

static uint8_t buf[INPUT_MAX];
static char current[4096];  /* the input being replayed, for the abort message */

static void on_abort(int signo)
{
    static const char what[] = "fuzz-replay: the input was ";
    (void)!write(STDERR_FILENO, what, sizeof(what) - 1);
    (void)!write(STDERR_FILENO, current, strlen(current));
    (void)!write(STDERR_FILENO, "\n", 1);
    signal(signo, SIG_DFL);
    raise(signo);
}

static int replay_file(const char *path, unsigned long *count)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        perror(path);
        return -1;
    }
    const size_t len = fread(buf, 1, sizeof(buf), f);
    const int failed = ferror(f);
    fclose(f);
    if (failed) {
        perror(path);
        return -1;
    }
    (void)snprintf(current, sizeof(current), "%s", path);
    (void)LLVMFuzzerTestOneInput(buf, len);
    (*count)++;
    return 0;
}

static int replay(const char *path, unsigned long *count)
{
    struct stat st;
    if (stat(path, &st) != 0) {
        perror(path);
        return -1;
    }
    if (!S_ISDIR(st.st_mode)) {
        return replay_file(path, count);
    }
    struct dirent **names = NULL;
    const int n = scandir(path, &names, NULL, alphasort);
    if (n < 0) {
        perror(path);
        return -1;
    }
    int rc = 0;
    for (int i = 0; i < n; i++) {
        if (rc == 0 && names[i]->d_name[0] != '.') {
            char full[4096];
            (void)snprintf(full, sizeof(full), "%s/%s", path, names[i]->d_name);
            rc = replay(full, count);
        }
        free(names[i]);
    }
    free(names);
    return rc;
}

int main(int argc, char *argv[])
{
    unsigned long count = 0;
    signal(SIGABRT, on_abort);
    for (int i = 1; i < argc; i++) {
        if (replay(argv[i], &count) != 0) {
            return 2;
        }
    }
    printf("fuzz-replay: %lu passed, 0 failed\n", count);
    return 0;
}
