/*
 * malloc_count.c - an LD_PRELOAD library that counts heap calls of a process.
 *
 *     cc -O2 -shared -fPIC bench/malloc_count.c -o malloc-count.so -ldl
 *     COCONTOUR_MALLOC_COUNT_OUT=counts.txt LD_PRELOAD=./malloc-count.so PROGRAM ...
 *
 * At exit it appends one line to the file named by COCONTOUR_MALLOC_COUNT_OUT
 * (stderr if unset):
 *
 *     malloc-count pid 123: malloc 4 calloc 1 realloc 0 memalign 0 free 2 bytes 5120
 *
 * The bench runs the real firmware node for a few cycles and for a few
 * thousand: the difference is what the cycles allocate (must be zero).
 * dlsym() may itself call calloc before the real one is known; those calls
 * are served from a small static pool (counted too, never freed).
 */
#define _GNU_SOURCE

#include <dlfcn.h>
#include <fcntl.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static void *(*real_malloc)(size_t);
static void *(*real_calloc)(size_t, size_t);
static void *(*real_realloc)(void *, size_t);
static void (*real_free)(void *);
static int (*real_posix_memalign)(void **, size_t, size_t);
static void *(*real_aligned_alloc)(size_t, size_t);
static void *(*real_memalign)(size_t, size_t);

static unsigned long n_malloc, n_calloc, n_realloc, n_memalign, n_free;
static unsigned long long n_bytes;

static _Alignas(16) unsigned char pool[8192];
static size_t pool_used;
static int resolving;

static void *pool_alloc(size_t size)
{
    size = (size + 15u) & ~(size_t)15u;
    if (pool_used + size > sizeof(pool)) {
        return NULL;
    }
    void *p = pool + pool_used;
    pool_used += size;
    return p;
}

static int in_pool(const void *p)
{
    return (const unsigned char *)p >= pool && (const unsigned char *)p < pool + sizeof(pool);
}

static void resolve(void)
{
    if (real_malloc != NULL || resolving) {
        return;
    }
    resolving = 1;
    real_malloc = (void *(*)(size_t))dlsym(RTLD_NEXT, "malloc");
    real_calloc = (void *(*)(size_t, size_t))dlsym(RTLD_NEXT, "calloc");
    real_realloc = (void *(*)(void *, size_t))dlsym(RTLD_NEXT, "realloc");
    real_free = (void (*)(void *))dlsym(RTLD_NEXT, "free");
    real_posix_memalign = (int (*)(void **, size_t, size_t))dlsym(RTLD_NEXT, "posix_memalign");
    real_aligned_alloc = (void *(*)(size_t, size_t))dlsym(RTLD_NEXT, "aligned_alloc");
    real_memalign = (void *(*)(size_t, size_t))dlsym(RTLD_NEXT, "memalign");
    resolving = 0;
}

void *malloc(size_t size)
{
    resolve();
    n_malloc++;
    n_bytes += size;
    return real_malloc != NULL ? real_malloc(size) : pool_alloc(size);
}

void *calloc(size_t n, size_t size)
{
    resolve();
    n_calloc++;
    n_bytes += (unsigned long long)n * size;
    if (real_calloc == NULL) {
        void *p = pool_alloc(n * size);
        if (p != NULL) {
            memset(p, 0, n * size);
        }
        return p;
    }
    return real_calloc(n, size);
}

void *realloc(void *p, size_t size)
{
    resolve();
    n_realloc++;
    n_bytes += size;
    if (in_pool(p)) {
        void *q = real_malloc(size);
        if (q != NULL) {
            memcpy(q, p, size);
        }
        return q;
    }
    return real_realloc(p, size);
}

void free(void *p)
{
    if (p == NULL || in_pool(p)) {
        return;
    }
    resolve();
    n_free++;
    real_free(p);
}

int posix_memalign(void **out, size_t align, size_t size)
{
    resolve();
    n_memalign++;
    n_bytes += size;
    return real_posix_memalign(out, align, size);
}

void *aligned_alloc(size_t align, size_t size)
{
    resolve();
    n_memalign++;
    n_bytes += size;
    return real_aligned_alloc(align, size);
}

void *memalign(size_t align, size_t size)
{
    resolve();
    n_memalign++;
    n_bytes += size;
    return real_memalign(align, size);
}

__attribute__((destructor)) static void report(void)
{
    char line[256];
    const int len = snprintf(line, sizeof(line),
                             "malloc-count pid %ld: malloc %lu calloc %lu realloc %lu memalign %lu "
                             "free %lu bytes %llu\n",
                             (long)getpid(), n_malloc, n_calloc, n_realloc, n_memalign, n_free,
                             n_bytes);
    if (len <= 0) {
        return;
    }
    const char *path = getenv("COCONTOUR_MALLOC_COUNT_OUT");
    int fd = 2;
    if (path != NULL && path[0] != '\0') {
        fd = open(path, O_WRONLY | O_CREAT | O_APPEND, 0644);
        if (fd < 0) {
            fd = 2;
        }
    }
    const size_t n = (size_t)len < sizeof(line) ? (size_t)len : sizeof(line) - 1;
    if (write(fd, line, n) < 0) {
        /* nothing more to do at exit */
    }
    if (fd != 2) {
        close(fd);
    }
}
