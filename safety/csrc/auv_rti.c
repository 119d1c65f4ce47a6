/* The RTI step of safety/rti.py (RTISolver.solve, _qp_step, _norm_curvature, _shift_duals)
 * on the CasADi-generated QP data, rollout and rate functions. */
#include <math.h>
#include <string.h>

#include "auv_filter_internal.h"

#define NV AF_NV
#define NR AF_NR
#define RPS AF_RPS

/* _shift_duals: every stage's block of the multipliers one stage forward, the last kept */
static void shift_duals(const double *lam, double *out) {
    for (int i = 0; i < NV - 4; i++) out[i] = lam[i + 4];
    for (int i = NV - 4; i < NV; i++) out[i] = lam[i];
    const double *src = lam + NV;
    double *dst = out + NV;
    for (int i = 0; i < NR - RPS; i++) dst[i] = src[i + RPS];
    for (int i = NR - RPS; i < NR; i++) dst[i] = src[i];
}

#if AF_ROBUST
/* _norm_curvature: sum_k w_k J_k^T (d^2 ||xi_k||) J_k over the stages whose robust rows had
 * a multiplier in the last QP, added to the row-major Hessian H; 0 when there was none. */
static int add_norm_curvature(auv_filter *s, const double *U, const double *p, double *H) {
    double w[AF_N];
    int active[AF_N], n_active = 0;
    for (int k = 0; k < AF_N; k++) {
        double v = 0.0;
        for (int j = 0; j < AF_K; j++)
            v += fabs(s->lam[NV + k * RPS + 6 + j]) * p[AF_P_E_GRAD + j];
        w[k] = v;
        if (v > 0.0) active[n_active++] = k;
    }
    if (!n_active) return 0;
    s->ws->arg[0] = U, s->ws->arg[1] = p;
    s->ws->res[0] = s->ws->xi, s->ws->res[1] = s->ws->J_xi;
    rti_rates(s->ws->arg, s->ws->res, s->ws->iw, s->ws->w, 0);
    const long ld = 8 * AF_N; /* J_xi is (8 N) x NV, column-major */
    double Jx[AF_N][NV], c[AF_N], c2[AF_N];
    for (int a = 0; a < n_active; a++) {
        int k = active[a];
        const double *x = s->ws->xi + 8 * k;
        double q = 0.0;
        for (int i = 0; i < 8; i++) q += x[i] * x[i];
        double norm = sqrt(q + AF_RATE_NORM_EPS * AF_RATE_NORM_EPS);
        for (int j = 0; j < NV; j++) {
            double v = 0.0;
            for (int i = 0; i < 8; i++) v += x[i] * s->ws->J_xi[(8 * k + i) + ld * j];
            Jx[a][j] = v;
        }
        c[a] = w[k] / norm;
        c2[a] = c[a] / (norm * norm);
    }
    for (int j = 0; j < NV; j++)
        for (int l = 0; l < NV; l++) {
            double first = 0.0, second = 0.0;
            for (int a = 0; a < n_active; a++) {
                int k = active[a];
                double v = 0.0;
                for (int i = 0; i < 8; i++)
                    v += s->ws->J_xi[(8 * k + i) + ld * j] * s->ws->J_xi[(8 * k + i) + ld * l];
                first += c[a] * v;
                second += c2[a] * Jx[a][j] * Jx[a][l];
            }
            H[j * NV + l] += first - second;
        }
    return 1;
}
#endif

/* _qp_step: the QP at U, hard rows first, the slack form when they are infeasible. Writes
 * s->ws->dU and the violations; returns DAQP's exit flag. */
static int qp_step(auv_filter *s, const double *U, const double *p, const double *lam0) {
    auv_filter_output *o = &s->out;
    s->ws->arg[0] = U, s->ws->arg[1] = p;
    s->ws->res[0] = s->ws->H, s->ws->res[1] = s->ws->f, s->ws->res[2] = s->ws->g, s->ws->res[3] = s->ws->JgT;
    rti_qp(s->ws->arg, s->ws->res, s->ws->iw, s->ws->w, 0);
    /* DAQP reads the column-major buffers as row-major: H^T = H and J_g */
#if AF_ROBUST
    if (s->has_lam) add_norm_curvature(s, U, p, s->ws->H);
#endif
    for (int i = 0; i < NV; i++) {
        s->ws->lower[i] = -AF_TAU_MAX[i % 4] - U[i];
        s->ws->upper[i] = AF_TAU_MAX[i % 4] - U[i];
    }
    for (int r = 0; r < NR; r++) {
        s->ws->lower[NV + r] = -s->ws->g[r];
        s->ws->upper[NV + r] = QP_INF;
    }
    int it = 0, soft = 0;
    int flag = auv_qp_solve(&s->ws->arena, NV, NV + NR, NV, s->ws->H, s->ws->f, s->ws->JgT, s->ws->upper, s->ws->lower, s->ws->sense,
                            lam0, s->ws->dU, s->ws->qp_lam, &it);
    int iterations = it;
    if (flag != 1) { /* infeasible, or cycling on nearly dependent rows: the slack form */
        soft = 1;
        memset(s->ws->H_s, 0, sizeof s->ws->H_s);
        for (int r = 0; r < NV; r++) memcpy(s->ws->H_s + r * AF_NVS, s->ws->H + r * NV, NV * sizeof(double));
        double top = AF_CBF_SLACK_WEIGHT > AF_SPEED_SLACK_WEIGHT ? AF_CBF_SLACK_WEIGHT
                                                                 : AF_SPEED_SLACK_WEIGHT;
        for (int i = NV; i < AF_NVS; i++) s->ws->H_s[i * AF_NVS + i] = 1e-6 * top * 1.0;
        memcpy(s->ws->f_s, s->ws->f, NV * sizeof(double));
        /* the slacks of soft_slack_map: every stage's K CBF slacks, then every stage's 3
         * speed-axis slacks */
        for (int i = 0; i < AF_N * AF_K; i++) s->ws->f_s[NV + i] = AF_CBF_SLACK_WEIGHT;
        for (int i = AF_N * AF_K; i < AF_NS; i++) s->ws->f_s[NV + i] = AF_SPEED_SLACK_WEIGHT;
        for (int r = 0; r < NR; r++) {
            double *row = s->ws->A_s + r * AF_NVS;
            memcpy(row, s->ws->JgT + r * NV, NV * sizeof(double));
            memset(row + NV, 0, AF_NS * sizeof(double));
            int k = r / RPS, j = r % RPS;
            row[NV + (j < 6 ? AF_N * AF_K + 3 * k + j % 3 : AF_K * k + j - 6)] = 1.0;
        }
        for (int i = 0; i < NV; i++) {
            s->ws->lower_s[i] = s->ws->lower[i];
            s->ws->upper_s[i] = s->ws->upper[i];
        }
        for (int i = NV; i < AF_NVS; i++) {
            s->ws->lower_s[i] = 0.0;
            s->ws->upper_s[i] = QP_INF;
        }
        for (int r = 0; r < NR; r++) {
            s->ws->lower_s[AF_NVS + r] = s->ws->lower[NV + r];
            s->ws->upper_s[AF_NVS + r] = QP_INF;
        }
        flag = auv_qp_solve(&s->ws->arena, AF_NVS, AF_NVS + NR, AF_NVS, s->ws->H_s, s->ws->f_s, s->ws->A_s, s->ws->upper_s,
                            s->ws->lower_s, s->ws->sense, NULL, s->ws->z_s, s->ws->qp_lam, &it);
        iterations += it;
        memcpy(s->ws->dU, s->ws->z_s, NV * sizeof(double));
        memmove(s->ws->qp_lam + NV, s->ws->qp_lam + AF_NVS, NR * sizeof(double));
    }
    if (flag == 1) {
        for (int i = 0; i < NV + NR; i++) {
            double v = s->ws->qp_lam[i];
            s->lam[i] = fabs(v) < TINY ? 0.0 : v;
        }
        s->has_lam = 1;
    } else {
        s->has_lam = 0;
    }
    for (int r = 0; r < NR; r++) {
        double v = 0.0;
        for (int j = 0; j < NV; j++) v += s->ws->JgT[r * NV + j] * s->ws->dU[j];
        v = -(s->ws->g[r] + v);
        v = v > 0.0 ? v : 0.0;
        int k = r / RPS, j = r % RPS;
        if (j < 6)
            o->speed_violation[k * 6 + j] = v;
        else
            o->cbf_violation[k * AF_K + j - 6] = v;
    }
    o->qp_exitflag = flag;
    o->qp_iterations = iterations;
    o->soft = soft;
    return flag;
}

static void rollout(auv_filter *s, const double *U, const double *p) {
    s->ws->arg[0] = U, s->ws->arg[1] = p;
    s->ws->res[0] = s->out.X;
    rti_rollout(s->ws->arg, s->ws->res, s->ws->iw, s->ws->w, 0);
}

void rti_solve(auv_filter *s, const double u_prop[4]) {
    auv_filter_output *o = &s->out;
    const double *p = o->p;
    double U[NV];
    const double *lam0 = NULL;
    int iterations;
    if (!s->has_U) {
        for (int i = 0; i < NV; i++) U[i] = 0.0;
        if (AF_FILTER)
            for (int i = 0; i < NV; i++) {
                double t = AF_TAU_MAX[i % 4];
                U[i] = u_prop[i % 4] < -t ? -t : (u_prop[i % 4] > t ? t : u_prop[i % 4]);
            }
        iterations = AF_COLD_ITERATIONS;
    } else {
        memcpy(U, s->U + 4, (NV - 4) * sizeof(double));
        memcpy(U + NV - 4, s->U + NV - 4, 4 * sizeof(double));
        if (s->has_lam) {
            shift_duals(s->lam, s->ws->lam0);
            lam0 = s->ws->lam0;
        }
        iterations = AF_RTI_ITERATIONS;
    }
    int it, flag = 0;
    for (it = 1; it <= iterations; it++) {
        flag = qp_step(s, U, p, lam0);
        if (flag != 1) {
            s->has_U = s->has_lam = 0;
            memcpy(o->U, U, sizeof U);
            rollout(s, U, p);
            o->mpc_iterations = it;
            o->success = 0;
            return;
        }
        double biggest = 0.0;
        for (int i = 0; i < NV; i++) {
            double d = s->ws->dU[i];
            if (fabs(d) < TINY) d = 0.0;
            double t = AF_TAU_MAX[i % 4], v = U[i] + d;
            U[i] = v < -t ? -t : (v > t ? t : v);
            double r = fabs(d) / t;
            if (r > biggest) biggest = r;
        }
        /* the next iteration starts from this QP's multipliers */
        memcpy(s->ws->lam0, s->lam, sizeof s->lam);
        lam0 = s->ws->lam0;
        if (biggest < AF_TOLERANCE) break;
    }
    if (it > iterations) it = iterations;
    memcpy(s->U, U, sizeof U);
    s->has_U = 1;
    memcpy(o->U, U, sizeof U);
    rollout(s, U, p);
    o->mpc_iterations = it;
    int finite = 1;
    for (int i = 0; i < NV; i++)
        if (!isfinite(U[i])) finite = 0;
    o->success = flag == 1 && finite;
}
