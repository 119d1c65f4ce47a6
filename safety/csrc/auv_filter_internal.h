/* The filter's state, shared by the C files of the step (not part of the API). */
#ifndef AUV_FILTER_INTERNAL_H
#define AUV_FILTER_INTERNAL_H

#include "auv_filter.h"
#include "auv_arena.h"
#include "auv_generated.h"

#define NM AF_NMHE
#define TINY 1e-200
#define QP_INF 1e30
#ifndef AF_ARENA_BYTES
#define AF_ARENA_BYTES (1L << 20)
#endif

/* What one step computes and forgets: the QP's buffers and the CasADi work arrays. A filter
 * owns one; the batched step lends the first filter's to all (one copy in the caches). */
typedef struct {
    double S[8 * 3 * NM];
    double H[AF_NV * AF_NV], f[AF_NV], g[AF_NR], JgT[AF_NV * AF_NR];
    double lower[AF_NV + AF_NR], upper[AF_NV + AF_NR], dU[AF_NV];
    double lam0[AF_NV + AF_NR], qp_lam[AF_NVS + AF_NR];
    int sense[AF_NVS + AF_NR];
    double H_s[AF_NVS * AF_NVS], A_s[AF_NR * AF_NVS], f_s[AF_NVS];
    double lower_s[AF_NVS + AF_NR], upper_s[AF_NVS + AF_NR], z_s[AF_NVS];
    double curv[AF_NV * AF_NV];
#if AF_ROBUST
    double xi[8 * AF_N], J_xi[8 * AF_N * AF_NV];
#endif
    double mhe_cost1[1], mhe_grad[16], mhe_hess[256];
    auv_arena arena;                     /* DAQP's memory (AF_ARENA_BYTES, after the struct) */
    /* CasADi work arrays (after the struct, in the same allocation) */
    const double **arg;
    double **res;
    casadi_int *iw;
    double *w;
} auv_scratch;

/* What a filter keeps from step to step (copied whole by save and load). */
struct auv_filter {
    long block_size;
    int max_obs, n_obs, ready;
    /* the task */
    double goal[3], goal_heading, heading_weight;
    /* MHE: window (column by column), warm start, bound memory */
    double Y[4 * (NM + 1)], Um[4 * NM], z[16], x_tilde[8], w_tilde[8], X[8 * (NM + 1)];
    double g_hist[AF_MEM];
    long updates;
    /* RTI: linearisation point and multipliers */
    double U[AF_NV], lam[AF_NV + AF_NR];
    int has_U, has_lam;
    /* controller */
    double plan[AF_NV], u_prev[4];
    int has_plan, plan_age;
    long failures, slot_overflows, steps;
    auv_filter_output out;
    /* in the block after the struct, max_obs each */
    double *centers, *radii, *e_hist, *e_h, *e_grad, *clearance;
    int *order;
    auv_scratch *ws, *own_ws;
};

/* safety/rti.py, RTISolver.solve: fills out.U, X, the violations, success and the counts */
void rti_solve(auv_filter *s, const double u_prop[4]);

/* daqp.solve(H, f, A, bupper, blower, sense, dual_start=lam0) of the Python package: DAQP's
 * quadprog with the active set started from the signs of lam0 (NULL: cold). Returns the
 * exit flag. */
int auv_qp_solve(auv_arena *arena, int n, int m, int ms, double *H, double *f, double *A,
                 double *bupper, double *blower, int *sense, const double *lam0, double *x,
                 double *lam, int *iterations);

#endif
