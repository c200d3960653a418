/* agv_ftc.c: C API of the generated controller (see agv_ftc.h). */
#include <math.h>

#include "agv_ftc.h"
#include "agv_ftc_kernels.h"

/* fixed trip counts: the execution path does not depend on the data */
static int all_finite(const double *v, int n)
{
    int ok = 1, i;
    for (i = 0; i < n; ++i) ok &= isfinite(v[i]) ? 1 : 0;
    return ok;
}

static void copy(double *dst, const double *src, int n)
{
    int i;
    for (i = 0; i < n; ++i) dst[i] = src[i];
}

static int all_moderate(const double *v, int n)
{
    int ok = 1, i;
    for (i = 0; i < n; ++i) ok &= fabs(v[i]) <= AGV_FTC_MAX_ABS ? 1 : 0;
    return ok;
}

static int all_inside(const double *v, const double *lo, const double *hi, int n)
{
    int ok = 1, i;
    for (i = 0; i < n; ++i) ok &= (v[i] >= lo[i] && v[i] <= hi[i]) ? 1 : 0;
    return ok;
}

const double agv_ftc_x_lo[AGV_FTC_NX] = {-HUGE_VAL, -HUGE_VAL, -0.7853981633974483, 10.0, -2.0, -1.0};
const double agv_ftc_x_hi[AGV_FTC_NX] = {HUGE_VAL, HUGE_VAL, 0.7853981633974483, 20.0, 2.0, 1.0};
const double agv_ftc_u_lo[AGV_FTC_NU] = {-HUGE_VAL, -HUGE_VAL};
const double agv_ftc_u_hi[AGV_FTC_NU] = {HUGE_VAL, HUGE_VAL};

int agv_ftc_init(agv_ftc_state *s, const double xhat0[AGV_FTC_NX], const double xr0[AGV_FTC_NX])
{
    int i;
    if (!s || !xhat0 || !xr0) return AGV_FTC_E_NULL;
    if (!all_finite(xhat0, AGV_FTC_NX) || !all_finite(xr0, AGV_FTC_NX)) return AGV_FTC_E_NONFINITE;
    if (!all_moderate(xhat0, AGV_FTC_NX) || !all_moderate(xr0, AGV_FTC_NX)) return AGV_FTC_E_RANGE;
    for (i = 0; i < AGV_FTC_N; ++i) {
        s->xhat[i] = i < AGV_FTC_NX ? xhat0[i] : 0.0;
        s->xr[i] = i < AGV_FTC_NX ? xr0[i] : 0.0;
    }
    s->steps = 0;
    return AGV_FTC_OK;
}

int agv_ftc_step(agv_ftc_state *s, const double y[AGV_FTC_NY], const double r[AGV_FTC_NR],
                double u[AGV_FTC_NU])
{
    double u_tmp[AGV_FTC_NU], xhat_tmp[AGV_FTC_N], xr_tmp[AGV_FTC_N];
    double t;
    int st;
    if (!s || !y || !r || !u) return AGV_FTC_E_NULL;
    t = (double)s->steps * AGV_FTC_DT;
    if (!all_finite(y, AGV_FTC_NY) || !all_finite(r, AGV_FTC_NR)) return AGV_FTC_E_NONFINITE;
    if (!all_moderate(y, AGV_FTC_NY) || !all_moderate(r, AGV_FTC_NR)) return AGV_FTC_E_RANGE;
    {
        const double *arg[agv_ftc_k_step_SZ_ARG > 0 ? agv_ftc_k_step_SZ_ARG : 1] = {s->xhat, s->xr, y, r, &t};
        double *res[agv_ftc_k_step_SZ_RES > 0 ? agv_ftc_k_step_SZ_RES : 1] = {u_tmp, xhat_tmp, xr_tmp};
        casadi_int iw[agv_ftc_k_step_SZ_IW > 0 ? agv_ftc_k_step_SZ_IW : 1];
        double w[agv_ftc_k_step_SZ_W > 0 ? agv_ftc_k_step_SZ_W : 1];
        if (agv_ftc_k_step(arg, res, iw, w, 0) != 0) return AGV_FTC_E_KERNEL;
    }
    if (!all_finite(u_tmp, AGV_FTC_NU) || !all_finite(xhat_tmp, AGV_FTC_N)
        || !all_finite(xr_tmp, AGV_FTC_N)) return AGV_FTC_E_NONFINITE;
    st = !all_inside(s->xhat, agv_ftc_x_lo, agv_ftc_x_hi, AGV_FTC_NX) ? AGV_FTC_W_REGION
         : !all_inside(u_tmp, agv_ftc_u_lo, agv_ftc_u_hi, AGV_FTC_NU) ? AGV_FTC_W_INPUT : AGV_FTC_OK;
    copy(u, u_tmp, AGV_FTC_NU);
    copy(s->xhat, xhat_tmp, AGV_FTC_N);
    copy(s->xr, xr_tmp, AGV_FTC_N);
    s->steps += 1;
    return st;
}

int agv_ftc_membership(const double x[AGV_FTC_NX], double h[AGV_FTC_RULES])
{
    double h_tmp[AGV_FTC_RULES];
    if (!x || !h) return AGV_FTC_E_NULL;
    if (!all_finite(x, AGV_FTC_NX)) return AGV_FTC_E_NONFINITE;
    {
        const double *arg[agv_ftc_k_membership_SZ_ARG > 0 ? agv_ftc_k_membership_SZ_ARG : 1] = {x};
        double *res[agv_ftc_k_membership_SZ_RES > 0 ? agv_ftc_k_membership_SZ_RES : 1] = {h_tmp};
        casadi_int iw[agv_ftc_k_membership_SZ_IW > 0 ? agv_ftc_k_membership_SZ_IW : 1];
        double w[agv_ftc_k_membership_SZ_W > 0 ? agv_ftc_k_membership_SZ_W : 1];
        if (agv_ftc_k_membership(arg, res, iw, w, 0) != 0) return AGV_FTC_E_KERNEL;
    }
    if (!all_finite(h_tmp, AGV_FTC_RULES)) return AGV_FTC_E_NONFINITE;
    copy(h, h_tmp, AGV_FTC_RULES);
    return AGV_FTC_OK;
}

int agv_ftc_control(const double xhat[AGV_FTC_N], const double xr[AGV_FTC_N], const double r[AGV_FTC_NR],
                   double u[AGV_FTC_NU])
{
    double u_tmp[AGV_FTC_NU];
    if (!xhat || !xr || !r || !u) return AGV_FTC_E_NULL;
    if (!all_finite(xhat, AGV_FTC_N)) return AGV_FTC_E_NONFINITE;
    if (!all_finite(xr, AGV_FTC_N)) return AGV_FTC_E_NONFINITE;
    if (!all_finite(r, AGV_FTC_NR)) return AGV_FTC_E_NONFINITE;
    {
        const double *arg[agv_ftc_k_control_SZ_ARG > 0 ? agv_ftc_k_control_SZ_ARG : 1] = {xhat, xr, r};
        double *res[agv_ftc_k_control_SZ_RES > 0 ? agv_ftc_k_control_SZ_RES : 1] = {u_tmp};
        casadi_int iw[agv_ftc_k_control_SZ_IW > 0 ? agv_ftc_k_control_SZ_IW : 1];
        double w[agv_ftc_k_control_SZ_W > 0 ? agv_ftc_k_control_SZ_W : 1];
        if (agv_ftc_k_control(arg, res, iw, w, 0) != 0) return AGV_FTC_E_KERNEL;
    }
    if (!all_finite(u_tmp, AGV_FTC_NU)) return AGV_FTC_E_NONFINITE;
    copy(u, u_tmp, AGV_FTC_NU);
    return AGV_FTC_OK;
}

int agv_ftc_observer_step(const double xhat[AGV_FTC_N], const double u[AGV_FTC_NU],
                         const double y[AGV_FTC_NY], double t, double xhat_next[AGV_FTC_N])
{
    double xhat_next_tmp[AGV_FTC_N];
    if (!xhat || !u || !y || !xhat_next) return AGV_FTC_E_NULL;
    if (!all_finite(xhat, AGV_FTC_N)) return AGV_FTC_E_NONFINITE;
    if (!all_finite(u, AGV_FTC_NU)) return AGV_FTC_E_NONFINITE;
    if (!all_finite(y, AGV_FTC_NY)) return AGV_FTC_E_NONFINITE;
    if (!all_finite(&t, 1)) return AGV_FTC_E_NONFINITE;
    {
        const double *arg[agv_ftc_k_observer_step_SZ_ARG > 0 ? agv_ftc_k_observer_step_SZ_ARG : 1] = {xhat, u, y, &t};
        double *res[agv_ftc_k_observer_step_SZ_RES > 0 ? agv_ftc_k_observer_step_SZ_RES : 1] = {xhat_next_tmp};
        casadi_int iw[agv_ftc_k_observer_step_SZ_IW > 0 ? agv_ftc_k_observer_step_SZ_IW : 1];
        double w[agv_ftc_k_observer_step_SZ_W > 0 ? agv_ftc_k_observer_step_SZ_W : 1];
        if (agv_ftc_k_observer_step(arg, res, iw, w, 0) != 0) return AGV_FTC_E_KERNEL;
    }
    if (!all_finite(xhat_next_tmp, AGV_FTC_N)) return AGV_FTC_E_NONFINITE;
    copy(xhat_next, xhat_next_tmp, AGV_FTC_N);
    return AGV_FTC_OK;
}

int agv_ftc_reference_step(const double xr[AGV_FTC_N], const double r[AGV_FTC_NR],
                          double xr_next[AGV_FTC_N])
{
    double xr_next_tmp[AGV_FTC_N];
    if (!xr || !r || !xr_next) return AGV_FTC_E_NULL;
    if (!all_finite(xr, AGV_FTC_N)) return AGV_FTC_E_NONFINITE;
    if (!all_finite(r, AGV_FTC_NR)) return AGV_FTC_E_NONFINITE;
    {
        const double *arg[agv_ftc_k_reference_step_SZ_ARG > 0 ? agv_ftc_k_reference_step_SZ_ARG : 1] = {xr, r};
        double *res[agv_ftc_k_reference_step_SZ_RES > 0 ? agv_ftc_k_reference_step_SZ_RES : 1] = {xr_next_tmp};
        casadi_int iw[agv_ftc_k_reference_step_SZ_IW > 0 ? agv_ftc_k_reference_step_SZ_IW : 1];
        double w[agv_ftc_k_reference_step_SZ_W > 0 ? agv_ftc_k_reference_step_SZ_W : 1];
        if (agv_ftc_k_reference_step(arg, res, iw, w, 0) != 0) return AGV_FTC_E_KERNEL;
    }
    if (!all_finite(xr_next_tmp, AGV_FTC_N)) return AGV_FTC_E_NONFINITE;
    copy(xr_next, xr_next_tmp, AGV_FTC_N);
    return AGV_FTC_OK;
}
