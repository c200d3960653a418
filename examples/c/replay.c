/* replay.c: run the generated AGV controller on a logged measurement file.
 *
 * Usage: agv_ftc_replay LOG
 * LOG, whitespace separated: first line the initial estimate of the six plant
 * states (also the initial reference state); then one line per sample with
 * y[AGV_FTC_NY] then r[AGV_FTC_NR]. Prints u[AGV_FTC_NU] per sample.
 */
#include <stdio.h>

#include "agv_ftc.h"

/* 1: n values read; 0: the file ended before the first one; -1: malformed or cut short */
static int read_values(FILE *f, double *v, int n)
{
    int i, got;
    for (i = 0; i < n; ++i) {
        got = fscanf(f, "%lf", &v[i]);
        if (got != 1) return (i == 0 && got == EOF) ? 0 : -1;
    }
    return 1;
}

int main(int argc, char **argv)
{
    agv_ftc_state s; /* the caller owns the state: no allocation anywhere */
    double x0[AGV_FTC_NX], y[AGV_FTC_NY], r[AGV_FTC_NR], u[AGV_FTC_NU];
    FILE *f;
    int k, status, more;
    if (argc != 2) {
        fprintf(stderr, "usage: %s LOG\n", argv[0]);
        return 2;
    }
    f = fopen(argv[1], "r");
    if (!f) {
        fprintf(stderr, "cannot open %s\n", argv[1]);
        return 2;
    }
    if (read_values(f, x0, AGV_FTC_NX) != 1 || agv_ftc_init(&s, x0, x0) != AGV_FTC_OK) {
        fprintf(stderr, "bad initial state in %s\n", argv[1]);
        fclose(f);
        return 2;
    }
    while ((more = read_values(f, y, AGV_FTC_NY)) == 1) {
        if (read_values(f, r, AGV_FTC_NR) != 1) {
            more = -1;
            break;
        }
        status = agv_ftc_step(&s, y, r, u);
        if (status < 0) { /* the state did not advance: this is sample s.steps + 1 */
            fprintf(stderr, "sample %lu: agv_ftc_step returned %d\n", s.steps + 1, status);
            fclose(f);
            return 1;
        }
        if (status > 0) /* taken, outside the box or the input range the design covers */
            fprintf(stderr, "sample %lu: warning %d (%s)\n", s.steps, status,
                    status == AGV_FTC_W_REGION ? "estimate outside the region"
                                               : "command outside its range");
        for (k = 0; k < AGV_FTC_NU; ++k) printf(k ? " %.17g" : "%.17g", u[k]);
        printf("\n");
    }
    fclose(f);
    if (more < 0) {
        fprintf(stderr, "sample %lu: malformed or incomplete line in %s (need %d numbers)\n",
                s.steps + 1, argv[1], AGV_FTC_NY + AGV_FTC_NR);
        return 2;
    }
    return 0;
}
