/* One step of the safety filter in C; see auv_filter.h. Each block names the Python code it
 * repeats; the order of the floating-point operations follows it, so that both give the
 * same numbers up to the last bits (tests/test_compiled_step.py holds them to 1e-12). */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "auv_filter_internal.h"



static double now(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* ---- the generated functions' work sizes ---- */
typedef int (*work_fn)(casadi_int *, casadi_int *, casadi_int *, casadi_int *);
static const work_fn WORK_FNS[] = {rti_qp_work, rti_rollout_work, mhe_normal_equations_work,
                                   mhe_trajectory_work,
#if AF_ROBUST
                                   rti_rates_work
#endif
};

static void work_sizes(casadi_int *n_arg, casadi_int *n_res, casadi_int *n_iw, casadi_int *n_w) {
    *n_arg = *n_res = *n_iw = *n_w = 0;
    for (size_t i = 0; i < sizeof(WORK_FNS) / sizeof(WORK_FNS[0]); i++) {
        casadi_int a, r, iw, w;
        WORK_FNS[i](&a, &r, &iw, &w);
        if (a > *n_arg) *n_arg = a;
        if (r > *n_res) *n_res = r;
        if (iw > *n_iw) *n_iw = iw;
        if (w > *n_w) *n_w = w;
    }
}

static long align8(long n) { return (n + 7) & ~7L; }

static long block_size_for(int max_obs) {
    long m = max_obs > 0 ? max_obs : 1;
    long size = align8((long)sizeof(struct auv_filter));
    size += align8(sizeof(double) * (3 * m + m + AF_MEM * m + 3 * m));
    size += align8(sizeof(int) * m);
    return size;
}

static void fix_pointers(auv_filter *s) {
    long m = s->max_obs > 0 ? s->max_obs : 1;
    char *p = (char *)s + align8((long)sizeof(struct auv_filter));
    double *d = (double *)p;
    s->centers = d, d += 3 * m;
    s->radii = d, d += m;
    s->e_hist = d, d += AF_MEM * m;
    s->e_h = d, d += m;
    s->e_grad = d, d += m;
    s->clearance = d, d += m;
    p += align8(sizeof(double) * (3 * m + m + AF_MEM * m + 3 * m));
    s->order = (int *)p;
}

static auv_scratch *scratch_create(void) {
    casadi_int a, r, iw, w;
    work_sizes(&a, &r, &iw, &w);
    long size = align8((long)sizeof(auv_scratch));
    size += align8(sizeof(double *) * (a + 1)) + align8(sizeof(double *) * (r + 1));
    size += align8(sizeof(casadi_int) * (iw + 1)) + align8(sizeof(double) * (w + 1));
    size += 64 + AF_ARENA_BYTES;
    auv_scratch *ws = (auv_scratch *)calloc(1, (size_t)size);
    if (!ws) return NULL;
    char *p = (char *)ws + align8((long)sizeof(auv_scratch));
    ws->arg = (const double **)p;
    p += align8(sizeof(double *) * (a + 1));
    ws->res = (double **)p;
    p += align8(sizeof(double *) * (r + 1));
    ws->iw = (casadi_int *)p;
    p += align8(sizeof(casadi_int) * (iw + 1));
    ws->w = (double *)p;
    p += align8(sizeof(double) * (w + 1));
    p += 64 - ((size_t)p % 64);
    ws->arena.base = (unsigned char *)p;
    ws->arena.size = AF_ARENA_BYTES;
    return ws;
}

auv_filter *auv_filter_create(int max_obstacles) {
    if (max_obstacles < 0) return NULL;
    long size = block_size_for(max_obstacles);
    auv_filter *s = (auv_filter *)calloc(1, (size_t)size);
    if (!s) return NULL;
    s->block_size = size;
    s->max_obs = max_obstacles;
    fix_pointers(s);
    s->ws = s->own_ws = scratch_create();
    if (!s->ws) {
        free(s);
        return NULL;
    }
    return s;
}

void auv_filter_destroy(auv_filter *f) {
    if (!f) return;
    free(f->own_ws);
    free(f);
}

long auv_filter_state_size(const auv_filter *f) { return f->block_size; }

void auv_filter_save(const auv_filter *f, void *buf) { memcpy(buf, f, (size_t)f->block_size); }

int auv_filter_load(auv_filter *f, const void *buf) {
    const auv_filter *src = (const auv_filter *)buf;
    if (src->block_size != f->block_size || src->max_obs != f->max_obs) return AF_ERROR;
    auv_scratch *own = f->own_ws;
    memcpy(f, buf, (size_t)f->block_size);
    f->ws = f->own_ws = own;
    fix_pointers(f);
    return 0;
}

const auv_filter_output *auv_filter_output_of(const auv_filter *f) { return &f->out; }
const double *auv_filter_e_h(const auv_filter *f) { return f->e_h; }
const double *auv_filter_e_grad(const auv_filter *f) { return f->e_grad; }
long auv_filter_output_size(void) { return (long)sizeof(auv_filter_output); }
const char *auv_filter_key(void) { return AF_KEY; }

/* ---- small helpers with NumPy's semantics ---- */

/* Python's and NumPy's float modulo: the result takes the divisor's sign. */
static double py_mod(double a, double b) {
    double m = fmod(a, b);
    if (m != 0.0) {
        if ((b < 0) != (m < 0)) m += b;
    } else {
        m = copysign(0.0, b);
    }
    return m;
}

/* auv_gym.dynamics.ssa */
static double ssa(double angle) { return py_mod(angle + M_PI, 2.0 * M_PI) - M_PI; }

static double clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

/* auv_gym.dynamics.body_velocity */
static void body_velocity(const double *x, double nu[4]) {
    double c = cos(x[3]), s = sin(x[3]);
    nu[0] = c * x[4] + s * x[5];
    nu[1] = -s * x[4] + c * x[5];
    nu[2] = x[6];
    nu[3] = x[7];
}

/* Solve H x = b for a symmetric positive definite H (n x n, column-major): Cholesky, as
 * LAPACK's dposv does. Returns 0, or 1 when H is not positive definite. */
static int cholesky_solve(int n, const double *H, const double *b, double *x, double *L) {
    for (int j = 0; j < n; j++) {
        double d = H[j + j * n];
        for (int k = 0; k < j; k++) d -= L[j + k * n] * L[j + k * n];
        if (!(d > 0.0)) return 1;
        d = sqrt(d);
        L[j + j * n] = d;
        for (int i = j + 1; i < n; i++) {
            double v = H[i + j * n];
            for (int k = 0; k < j; k++) v -= L[i + k * n] * L[j + k * n];
            L[i + j * n] = v / d;
        }
    }
    for (int i = 0; i < n; i++) {
        double v = b[i];
        for (int k = 0; k < i; k++) v -= L[i + k * n] * x[k];
        x[i] = v / L[i + i * n];
    }
    for (int i = n - 1; i >= 0; i--) {
        double v = x[i];
        for (int k = i + 1; k < n; k++) v -= L[k + i * n] * x[k];
        x[i] = v / L[i + i * n];
    }
    return 0;
}

/* ---- reset ---- */

int auv_filter_reset(auv_filter *f, const double y0[4], const double goal[3],
                     double goal_heading, double heading_weight, int n,
                     const double *centers, const double *radii) {
    if (!f || n < 0 || n > f->max_obs) return AF_ERROR;
    f->n_obs = n;
    memcpy(f->centers, centers, sizeof(double) * 3 * (size_t)n);
    memcpy(f->radii, radii, sizeof(double) * (size_t)n);
    memcpy(f->goal, goal, sizeof(double) * 3);
    f->goal_heading = goal_heading;
    f->heading_weight = heading_weight;
    /* MHE.reset(y0): a window at rest at y0 */
    for (int j = 0; j <= NM; j++)
        for (int i = 0; i < 4; i++) f->Y[i + 4 * j] = y0[i];
    memset(f->Um, 0, sizeof f->Um);
    double x_start[8] = {y0[0], y0[1], y0[2], y0[3], 0, 0, 0, 0};
    memcpy(f->z, x_start, sizeof x_start);
    memset(f->z + 8, 0, 8 * sizeof(double));
    memcpy(f->x_tilde, x_start, sizeof x_start);
    memset(f->w_tilde, 0, sizeof f->w_tilde);
    for (int j = 0; j <= NM; j++) memcpy(f->X + 8 * j, x_start, sizeof x_start);
    memset(f->e_hist, 0, sizeof(double) * AF_MEM * (size_t)(f->max_obs > 0 ? f->max_obs : 1));
    memset(f->g_hist, 0, sizeof f->g_hist);
    f->updates = 0;
    /* SafeMPC.reset and the controller's */
    f->has_U = f->has_lam = 0;
    f->has_plan = 0;
    f->plan_age = 0;
    memset(f->u_prev, 0, sizeof f->u_prev);
    f->failures = f->slot_overflows = f->steps = 0;
    memset(&f->out, 0, sizeof f->out);
    f->ready = 1;
    return 0;
}

/* ---- MHE.update ---- */

static void mhe_update(auv_filter *s, const double y_in[4]) {
    auv_filter_output *o = &s->out;
    double y[4] = {y_in[0], y_in[1], y_in[2], y_in[3]};
    y[3] = s->Y[3 + 4 * NM] + ssa(y[3] - s->Y[3 + 4 * NM]);
    memmove(s->Y, s->Y + 4, sizeof(double) * 4 * NM);
    memcpy(s->Y + 4 * NM, y, sizeof y);
    memmove(s->Um, s->Um + 4, sizeof(double) * 4 * (NM - 1));
    memcpy(s->Um + 4 * (NM - 1), s->u_prev, 4 * sizeof(double));
    memcpy(s->x_tilde, s->X + 8, 8 * sizeof(double));
    memcpy(s->w_tilde, s->z + 8, 8 * sizeof(double));
    double z[16];
    memcpy(z, s->x_tilde, 8 * sizeof(double));
    memcpy(z + 8, s->w_tilde, 8 * sizeof(double));
    double cost = INFINITY, step[16], rhs[16], L[256];
    int iterations = 0;
    for (int it = 1; it <= AF_MHE_MAX_ITERATIONS; it++) {
        iterations = it;
        s->ws->arg[0] = z, s->ws->arg[1] = s->Y, s->ws->arg[2] = s->Um;
        s->ws->arg[3] = s->x_tilde, s->ws->arg[4] = s->w_tilde;
        s->ws->res[0] = s->ws->mhe_cost1, s->ws->res[1] = s->ws->mhe_grad, s->ws->res[2] = s->ws->mhe_hess;
        mhe_normal_equations(s->ws->arg, s->ws->res, s->ws->iw, s->ws->w, 0);
        cost = s->ws->mhe_cost1[0];
        for (int i = 0; i < 16; i++) rhs[i] = -s->ws->mhe_grad[i];
        if (cholesky_solve(16, s->ws->mhe_hess, rhs, step, L)) {
            /* not expected (every direction of z carries a weight); the Python path takes a
             * least-squares step here, this one stops the iteration */
            break;
        }
        double ss = 0.0;
        for (int i = 0; i < 16; i++) z[i] = z[i] + step[i];
        for (int i = 0; i < 16; i++) ss += step[i] * step[i];
        if (ss < AF_MHE_TOLERANCE) break;
    }
    int ok = 1;
    for (int i = 0; i < 16; i++)
        if (!isfinite(z[i])) ok = 0;
    if (!ok) {
        memcpy(z, s->x_tilde, 8 * sizeof(double));
        memcpy(z + 8, s->w_tilde, 8 * sizeof(double));
    }
    memcpy(s->z, z, sizeof z);
    s->ws->arg[0] = s->z, s->ws->arg[1] = s->Um;
    s->ws->res[0] = s->X, s->ws->res[1] = s->ws->S;
    mhe_trajectory(s->ws->arg, s->ws->res, s->ws->iw, s->ws->w, 0);
    /* MHE._window_bounds: h(a) - h(b) = (a - b).(a + b) - 2 (a - b).c for every pair */
    const int n = s->n_obs;
    double *row = s->e_hist + (long)(s->updates % AF_MEM) * (s->max_obs > 0 ? s->max_obs : 1);
    for (int k = 0; k < n; k++) row[k] = 0.0;
    double g_max = 0.0;
    for (int i = 0; i < 3 * NM + NM + 1; i++) {
        const double *a, *b;
        if (i < 3 * NM) {
            a = s->ws->S + 8 * i, b = s->X + 8 * (i / 3);
        } else {
            a = s->Y + 4 * (i - 3 * NM), b = s->X + 8 * (i - 3 * NM);
        }
        double d0 = a[0] - b[0], d1 = a[1] - b[1], d2 = a[2] - b[2];
        double e = d0 * (a[0] + b[0]) + d1 * (a[1] + b[1]) + d2 * (a[2] + b[2]);
        for (int k = 0; k < n; k++) {
            const double *c = s->centers + 3 * k;
            double dc = d0 * c[0] + d1 * c[1] + d2 * c[2];
            double v = fabs(e - 2.0 * dc);
            if (v > row[k]) row[k] = v;
        }
        if (i < 3 * NM) {
            double q = d0 * d0 + d1 * d1 + d2 * d2;
            if (q > g_max) g_max = q;
        }
    }
    s->g_hist[s->updates % AF_MEM] = 2.0 * sqrt(g_max);
    s->updates++;
    double g_all = s->g_hist[0];
    for (int r = 1; r < AF_MEM; r++)
        if (s->g_hist[r] > g_all) g_all = s->g_hist[r];
    if (AF_E_GRAD_FLOOR > g_all) g_all = AF_E_GRAD_FLOOR;
    const long stride = s->max_obs > 0 ? s->max_obs : 1;
    for (int k = 0; k < n; k++) {
        double m = s->e_hist[k];
        for (int r = 1; r < AF_MEM; r++)
            if (s->e_hist[k + r * stride] > m) m = s->e_hist[k + r * stride];
        s->e_h[k] = m > AF_E_H_FLOOR ? m : AF_E_H_FLOOR;
        s->e_grad[k] = g_all;
    }
    memcpy(o->x_hat, s->X + 8 * NM, 8 * sizeof(double));
    memcpy(o->w_f, s->z + 8, 8 * sizeof(double));
    o->mhe_cost = cost;
    o->mhe_iterations = iterations;
    o->mhe_success = ok;
}

/* ---- slots.ReachBound and select_slots; Parameters.pack ---- */

static void select_and_pack(auv_filter *s, const double u_prop[4]) {
    auv_filter_output *o = &s->out;
    const double *x = o->x_hat;
    double nu[4];
    body_velocity(x, nu);
    double s0 = sqrt(nu[0] * (AF_INERTIA[0] * nu[0]) + nu[1] * (AF_INERTIA[1] * nu[1]) +
                     nu[2] * (AF_INERTIA[2] * nu[2]) + nu[3] * (AF_INERTIA[3] * nu[3]));
    const double *d = o->w_f + 4;
    double d_energy = AF_M_XY * (d[0] * d[0] + d[1] * d[1]) + AF_INERTIA[2] * (d[2] * d[2]);
    d_energy += AF_INERTIA[3] * (d[3] * d[3]);
    double b = AF_B_INPUT + AF_DISTURBANCE_MARGIN * sqrt(d_energy);
    const double T = AF_HORIZON_TIME;
    o->reach = (s0 * T + 0.5 * b * T * T) / AF_SQRT_M_MIN;
    /* clearance to the robust surface, then the K smallest, nearest first */
    const int n = s->n_obs;
    for (int i = 0; i < n; i++) {
        const double *c = s->centers + 3 * i;
        double dx = c[0] - x[0], dy = c[1] - x[1], dz = c[2] - x[2];
        double eh = s->e_h[i] > 0.0 ? s->e_h[i] : 0.0;
        s->clearance[i] = sqrt(dx * dx + dy * dy + dz * dz) - sqrt(s->radii[i] * s->radii[i] + eh);
    }
    int k = n < AF_K ? n : AF_K;
    for (int i = 0; i < n; i++) s->order[i] = i;
    for (int j = 0; j < k; j++) { /* selection: the j-th smallest into place */
        int best = j;
        for (int i = j + 1; i < n; i++) {
            double ci = s->clearance[s->order[i]], cb = s->clearance[s->order[best]];
            if (ci < cb || (ci == cb && s->order[i] < s->order[best])) best = i;
        }
        int t = s->order[j];
        s->order[j] = s->order[best];
        s->order[best] = t;
    }
    double left = INFINITY;
    for (int i = k; i < n; i++)
        if (s->clearance[s->order[i]] < left) left = s->clearance[s->order[i]];
    o->nearest_left_out = left;
    o->overflow = left <= o->reach;
    o->n_slots = k;
    o->nearest = k ? s->clearance[s->order[0]] : INFINITY;
    double *p = o->p;
    memcpy(p + AF_P_X0, x, 8 * sizeof(double));
    memcpy(p + AF_P_GOAL, s->goal, 3 * sizeof(double));
    p[AF_P_GOAL + 3] = x[3] + remainder(s->goal_heading - x[3], 2 * M_PI);
    for (int j = 0; j < AF_K; j++) {
        if (j < k) {
            int i = s->order[j];
            o->slot_index[j] = i;
            memcpy(p + AF_P_CENTERS + 3 * j, s->centers + 3 * i, 3 * sizeof(double));
            p[AF_P_RADII + j] = s->radii[i];
            p[AF_P_ACTIVE + j] = 1.0;
            p[AF_P_E_H + j] = s->e_h[i];
            p[AF_P_E_GRAD + j] = s->e_grad[i];
        } else {
            o->slot_index[j] = -1;
            p[AF_P_CENTERS + 3 * j] = x[0] + AF_PARKED_OFFSET;
            p[AF_P_CENTERS + 3 * j + 1] = x[1] + 0.0;
            p[AF_P_CENTERS + 3 * j + 2] = x[2] + 0.0;
            p[AF_P_RADII + j] = 1.0;
            p[AF_P_ACTIVE + j] = 0.0;
            p[AF_P_E_H + j] = 0.0;
            p[AF_P_E_GRAD + j] = 0.0;
        }
    }
    memcpy(p + AF_P_W_F, o->w_f, 8 * sizeof(double));
    memcpy(p + AF_P_U_PROP, u_prop, 4 * sizeof(double));
    p[AF_P_HEADING_WEIGHT] = s->heading_weight;
}

/* ---- SafetyController.step ---- */

int auv_filter_step(auv_filter *s, const double y[4], const double *u_applied,
                    const double *u_prop, const double *x_oracle) {
    if (!s || !s->ready) return AF_ERROR;
    double t0 = now();
    auv_filter_output *o = &s->out;
    static const double ZERO4[4] = {0, 0, 0, 0};
    if (u_applied) memcpy(s->u_prev, u_applied, 4 * sizeof(double));
    mhe_update(s, y);
    double t1 = now();
    o->mhe_time = t1 - t0;
    if (x_oracle) memcpy(o->x_hat, x_oracle, 8 * sizeof(double));
    select_and_pack(s, u_prop ? u_prop : ZERO4);
    s->slot_overflows += o->overflow;
    rti_solve(s, u_prop ? u_prop : ZERO4);
    o->mpc_time = now() - t1;
    if (o->success) {
        for (int i = 0; i < 4; i++) o->tau[i] = clip(o->U[i], -AF_TAU_MAX[i], AF_TAU_MAX[i]);
        memcpy(s->plan, o->U, sizeof s->plan);
        s->has_plan = 1;
        s->plan_age = 0;
        o->status = AF_SOLVED;
    } else {
        double tau[4];
        s->failures++;
        s->plan_age++;
        if (s->has_plan && s->plan_age < AF_N) {
            memcpy(tau, s->plan + 4 * s->plan_age, sizeof tau);
            o->status = AF_SHIFTED_PLAN;
        } else {
            double nu[4];
            body_velocity(o->x_hat, nu);
            for (int i = 0; i < 4; i++) tau[i] = -AF_INERTIA[i] * nu[i] / AF_BRAKE_TIME_CONSTANT;
            o->status = AF_BRAKE;
        }
        for (int i = 0; i < 4; i++) o->tau[i] = clip(tau[i], -AF_TAU_MAX[i], AF_TAU_MAX[i]);
    }
    memcpy(s->u_prev, o->tau, sizeof s->u_prev);
    s->steps++;
    double slack = 0.0;
    if (o->n_slots) {
        slack = -INFINITY;
        for (int k = 0; k < AF_N; k++)
            for (int j = 0; j < o->n_slots; j++)
                if (o->cbf_violation[k * AF_K + j] > slack) slack = o->cbf_violation[k * AF_K + j];
    }
    o->cbf_slack = slack;
    o->first_slack_stage = -1;
    for (int k = 0; k < AF_N && o->first_slack_stage < 0; k++)
        for (int j = 0; j < o->n_slots; j++)
            if (o->cbf_violation[k * AF_K + j] > AF_CBF_SLACK_TOL) {
                o->first_slack_stage = k;
                break;
            }
    o->alloc_fallbacks = s->ws->arena.fallbacks;
    o->arena_high_water = (long)s->ws->arena.high_water;
    o->step_time = now() - t0;
    return o->status;
}

void auv_filter_step_many(auv_filter **filters, int n_envs, const double *ys,
                          const double *u_applied, const double *u_prop, int *status) {
    for (int e = 0; e < n_envs; e++) {
        /* one scratch for all: the step's buffers stay in the caches from env to env */
        auv_scratch *own = filters[e]->ws;
        filters[e]->ws = filters[0]->ws;
        status[e] = auv_filter_step(filters[e], ys + 4 * e, u_applied ? u_applied + 4 * e : NULL,
                                    u_prop ? u_prop + 4 * e : NULL, NULL);
        filters[e]->ws = own;
    }
}
