/* Run the generated AGV kernels with floating-point traps on, at the points read from stdin.
 *
 * Each stdin line: the NX plant states of one point. For each point the membership, control,
 * observer and full step kernels run with FE_DIVBYZERO, FE_INVALID and FE_OVERFLOW trapping
 * (SIGFPE ends the program); built with UBSan, a division by zero is reported too.
 * Prints "ok N" after N points.
 */
#define _GNU_SOURCE
#include <fenv.h>
#include <stdio.h>

#include "agv_ftc.h"

int main(void)
{
    double x[AGV_FTC_NX], h[AGV_FTC_RULES], xhat[AGV_FTC_N], xr[AGV_FTC_N], u[AGV_FTC_NU];
    double y[AGV_FTC_NY], r[AGV_FTC_NR], next[AGV_FTC_N];
    agv_ftc_state s;
    long n = 0;
    int i, status = 0;
    feenableexcept(FE_DIVBYZERO | FE_INVALID | FE_OVERFLOW);
    for (;;) {
        for (i = 0; i < AGV_FTC_NX; ++i) {
            if (scanf("%lf", &x[i]) != 1) {
                printf("ok %ld\n", n);
                return status;
            }
        }
        for (i = 0; i < AGV_FTC_N; ++i) xhat[i] = xr[i] = i < AGV_FTC_NX ? x[i] : 0.0;
        for (i = 0; i < AGV_FTC_NY; ++i) y[i] = x[i];
        for (i = 0; i < AGV_FTC_NR; ++i) r[i] = i < AGV_FTC_NX ? x[i] : 0.0;
        status |= agv_ftc_membership(x, h);
        status |= agv_ftc_control(xhat, xr, r, u);
        status |= agv_ftc_observer_step(xhat, u, y, 0.0, next);
        status |= agv_ftc_init(&s, x, x);
        status |= agv_ftc_step(&s, y, r, u);
        ++n;
    }
}
