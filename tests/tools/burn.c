/* A CPU burner to measure what any extra CPU costs a lockstep run (README, Performance).
 *
 *   cc -O2 -o /tmp/burn tests/tools/burn.c
 *   /tmp/burn SLEEP_US BURST_US SLICE_US
 *
 * Forever: sleep SLEEP_US, then burn BURST_US of CPU in slices of SLICE_US with a
 * sched_yield() between slices (none when SLICE_US >= BURST_US). On SIGTERM it prints the
 * wake-ups, the CPU burnt in slices ("work") and its whole CPU time, and exits. */
#include <sched.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/resource.h>
#include <time.h>
#include <unistd.h>

static long now_ns(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec * 1000000000L + t.tv_nsec;
}

static volatile long burnt_ns = 0;
static volatile long wakes = 0;

static void on_term(int sig) {
    (void)sig;
    struct rusage u;
    getrusage(RUSAGE_SELF, &u);
    double cpu = u.ru_utime.tv_sec + u.ru_utime.tv_usec / 1e6 + u.ru_stime.tv_sec +
                 u.ru_stime.tv_usec / 1e6;
    char b[200];
    int k = snprintf(b, sizeof b, "wakes %ld work %.3f s cpu %.3f s\n", wakes, burnt_ns / 1e9, cpu);
    if (write(2, b, (size_t)k) < 0) _exit(1);
    _exit(0);
}

int main(int argc, char **argv) {
    if (argc != 4) {
        fprintf(stderr, "usage: %s SLEEP_US BURST_US SLICE_US\n", argv[0]);
        return 2;
    }
    long sleep_us = atol(argv[1]), burst_us = atol(argv[2]), slice_us = atol(argv[3]);
    if (sleep_us < 0 || sleep_us >= 1000000 || burst_us <= 0 || slice_us <= 0) {
        fprintf(stderr, "SLEEP_US must be 0..999999, BURST_US and SLICE_US positive\n");
        return 2;
    }
    signal(SIGTERM, on_term);
    for (;;) {
        struct timespec s = {0, sleep_us * 1000};
        nanosleep(&s, 0);
        long done = 0;
        while (done < burst_us * 1000) {
            long t0 = now_ns();
            while (now_ns() - t0 < slice_us * 1000) {
            }
            done += now_ns() - t0;
            if (slice_us < burst_us) sched_yield();
        }
        burnt_ns += done;
        wakes++;
    }
}
