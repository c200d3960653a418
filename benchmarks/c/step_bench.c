/* step_bench.c: ns per call of agv_ftc_step, a loop of CALLS calls, REPEATS times.
 * There is no plant: the measurement fed back is the observer's own output
 * estimate, and the state is reset every 1000 calls (1 s of the loop) so that
 * it stays in the region; the reset is inside the timed loop and costs < 0.1%. */
#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#include "agv_ftc.h"

int main(int argc, char **argv)
{
    long calls = argc > 1 ? atol(argv[1]) : 1000000L;
    int repeats = argc > 2 ? atoi(argv[2]) : 5;
    double x0[AGV_FTC_NX] = {0.0, 0.5, 0.0, 15.0, 0.0, 0.0};
    double xr0[AGV_FTC_NX] = {0.0, 0.0, 0.0, 15.0, 0.0, 0.0};
    double r[AGV_FTC_NR] = {0.0, 0.0, 0.0, 15.0, 0.0, 0.0};
    double y[AGV_FTC_NY], u[AGV_FTC_NU];
    volatile double sink = 0.0;
    agv_ftc_state s;
    int rep, k, bad = 0;
    long i;
    for (rep = 0; rep < repeats; ++rep) {
        struct timespec t0, t1;
        agv_ftc_init(&s, x0, xr0);
        clock_gettime(CLOCK_MONOTONIC, &t0);
        for (i = 0; i < calls; ++i) {
            if (i % 1000 == 0) agv_ftc_init(&s, x0, xr0);
            for (k = 0; k < AGV_FTC_NY; ++k) y[k] = s.xhat[k] + 1e-3 * (double)(i % 7);
            bad |= agv_ftc_step(&s, y, r, u);
            sink += u[0];
        }
        clock_gettime(CLOCK_MONOTONIC, &t1);
        printf("%.3f\n", ((t1.tv_sec - t0.tv_sec) * 1e9 + (t1.tv_nsec - t0.tv_nsec)) / calls);
    }
    if (bad) {
        fprintf(stderr, "a step returned an error code\n");
        return 1;
    }
    return sink != sink; /* NaN check keeps sink alive */
}
