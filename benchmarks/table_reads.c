/*
 * Random reads of a learner-sized table on small and on huge pages: what a page walk costs.
 *
 *   cc -std=c99 -O2 benchmarks/table_reads.c -o table_reads && ./table_reads 0 && ./table_reads 1
 *
 * An 8 MiB table of doubles (2^20, the learner's default) in anonymous memory on a 2 MiB
 * boundary, on 4 KiB pages (argument 0) or asking for transparent huge pages (1: madvise
 * MADV_HUGEPAGE, Linux); each of 2,000 rounds first streams through 64 MiB (so that the table
 * is not cached) and then times 600 reads at random places (a control tick's Q values, with
 * every read on a line of its own: a bound above the ~70 distinct lines a tick reads). Prints
 * the mean and the maximum of a round (us) and how much of the process is in huge pages.
 */
#define _DEFAULT_SOURCE
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/mman.h>
#include <time.h>

static double now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

int main(int argc, char **argv)
{
    const size_t n = (size_t)1 << 20, bytes = n * sizeof(double), huge = (size_t)2 << 20;
    const size_t evict_bytes = (size_t)64 << 20;
    const int rounds = 2000, reads = 600;
    int want_huge = argc > 1 && atoi(argv[1]) != 0, r, k;
    char *raw = mmap(NULL, bytes + huge, PROT_READ | PROT_WRITE, MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    char *evict = malloc(evict_bytes);
    double *w, total = 0.0, worst = 0.0, sink = 0.0;
    uint64_t x = 12345u;
    uint32_t idx[600];
    size_t i;
    char line[256];
    FILE *f;
    if (raw == MAP_FAILED || evict == NULL) {
        fprintf(stderr, "table_reads: out of memory\n");
        return 1;
    }
    w = (double *)(((uintptr_t)raw + huge - 1) & ~(uintptr_t)(huge - 1));
#ifdef MADV_HUGEPAGE
    if (want_huge) {
        (void)madvise(w, bytes, MADV_HUGEPAGE);
    }
#endif
    for (i = 0; i < n; ++i) {
        w[i] = (double)i * 1e-9;
    }
    memset(evict, 1, evict_bytes);
    for (r = 0; r < rounds; ++r) {
        double t0, t;
        for (i = 0; i < evict_bytes; i += 64) {
            evict[i] += 1;
        }
        for (k = 0; k < reads; ++k) {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            idx[k] = (uint32_t)(x % n);
        }
        t0 = now_ns();
        for (k = 0; k < reads; ++k) {
            sink += w[idx[k]];
        }
        t = now_ns() - t0;
        total += t;
        worst = t > worst ? t : worst;
    }
    printf("%s pages: mean %.1f us, max %.1f us a round of %d reads (checksum %g)\n",
           want_huge ? "huge" : "small", total / rounds / 1e3, worst / 1e3, reads, sink);
    f = fopen("/proc/self/smaps_rollup", "r");
    while (f != NULL && fgets(line, sizeof line, f) != NULL) {
        if (strncmp(line, "AnonHugePages:", 14) == 0) {
            fputs(line, stdout);
        }
    }
    if (f != NULL) {
        fclose(f);
    }
    return 0;
}
