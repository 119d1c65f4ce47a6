/* The safety filter of auv-safe-gym as one C step: MHE (eq. 29), obstacle slots, the RTI
 * step of the safe MPC (eq. 30) with DAQP, and the controller's fallbacks.
 *
 * The problem's sizes and constants come from auv_filter_config.h, written by
 * safety/compiled/build.py for one (vehicle, dt, CBF variant, cost, configuration) together
 * with the CasADi-generated functions it calls (auv_generated.c). The Python reference is
 * safety/controller.py (SafetyController.step) with safety/mhe.py, safety/slots.py and
 * safety/rti.py; this file repeats their arithmetic step by step, in the same order.
 *
 * Life cycle (all memory is taken by auv_filter_create; reset and step allocate nothing,
 * DAQP's workspace included):
 *
 *     auv_filter *f = auv_filter_create(max_obstacles);
 *     auv_filter_reset(f, y0, goal, goal_heading, heading_weight, n, centers, radii);
 *     every 0.05 s:  status = auv_filter_step(f, y, u_applied, u_prop, NULL);
 *                    apply f->out.tau (N, N, N, N m, body frame)
 *     auv_filter_destroy(f);
 *
 * Units: y = eta = [x, y, z, psi] (m, rad, NED), inputs tau (N, N, N, N m).
 */
#ifndef AUV_FILTER_H
#define AUV_FILTER_H

#include "auv_filter_config.h"

#ifdef __cplusplus
extern "C" {
#endif

#define AF_NV (4 * AF_N)                 /* QP variables (inputs of the horizon) */
#define AF_RPS (6 + AF_K)                /* rows per stage: 6 speed rows, K CBF rows */
#define AF_NR (AF_RPS * AF_N)            /* QP rows */
#define AF_NS ((AF_K + 3) * AF_N)        /* slack variables of the soft form: one per CBF row,
                                            one per speed axis (both signs), every stage */
#define AF_NVS (AF_NV + AF_NS)

/* What auv_filter_step returns (and out.status holds). */
#define AF_SOLVED 0          /* the QP was solved (hard rows, or soft: see out.soft) */
#define AF_SHIFTED_PLAN 1    /* the QP failed: the next input of the last plan applied */
#define AF_BRAKE 2           /* the QP failed and no plan was left: the braking input */
#define AF_ERROR -1          /* bad arguments (NULL filter, step before reset) */

/* What one step did: the controller's ControlStep, flat. Per-obstacle values (e_h, e_grad
 * of every map obstacle) are in auv_filter.e_h and auv_filter.e_grad. */
typedef struct {
    double tau[4];               /* the input to apply now */
    int status;                  /* AF_SOLVED, AF_SHIFTED_PLAN or AF_BRAKE */
    int success;                 /* the QP was solved and the plan is finite */
    int soft;                    /* the hard QP was infeasible (or failed): the slack form solved */
    int qp_exitflag;             /* DAQP's exit flag of the last QP (1: solved) */
    int mpc_iterations;          /* Gauss-Newton steps of this RTI step */
    int qp_iterations;           /* active-set iterations of the last QP (hard + soft) */
    int mhe_iterations;
    int mhe_success;
    int n_slots;                 /* obstacles held in the slots (<= K) */
    int overflow;                /* an obstacle left out of the slots was within reach */
    int first_slack_stage;       /* first stage whose CBF rows needed slack (-1: none) */
    long alloc_fallbacks;        /* QP allocations the filter's buffer could not hold */
    long arena_high_water;       /* bytes of that buffer the QPs used at most */
    int slot_index[AF_K];        /* map indices, nearest first */
    double mhe_cost;
    double reach;                /* m the vehicle can move within the horizon */
    double nearest_left_out;     /* clearance of the nearest obstacle left out (inf: none) */
    double nearest;              /* clearance of the nearest obstacle (inf: none) */
    double cbf_slack;            /* largest CBF row violation of the filled slots */
    double mhe_time, mpc_time, step_time;  /* seconds */
    double x_hat[8], w_f[8];
    double X[8 * (AF_N + 1)];    /* predicted states, column by column */
    double U[AF_NV];             /* planned inputs, column by column */
    double cbf_violation[AF_N * AF_K];    /* row-major (stage, slot) */
    double speed_violation[AF_N * 6];
    double p[AF_NP];             /* the MPC's parameter vector of this step */
} auv_filter_output;

typedef struct auv_filter auv_filter;

/* Allocate a filter for maps of up to max_obstacles spheres; NULL if out of memory. */
auv_filter *auv_filter_create(int max_obstacles);
void auv_filter_destroy(auv_filter *f);

/* Start a run at measurement y0 (at rest) with the goal (p_B, psi_B, the heading weight of
 * the planner's cost) and a map of n spheres (centers row by row, n x 3). Returns 0, or
 * AF_ERROR if n exceeds the filter's max_obstacles. */
int auv_filter_reset(auv_filter *f, const double y0[4], const double goal[3],
                     double goal_heading, double heading_weight, int n,
                     const double *centers, const double *radii);

/* One control step: y = eta_k measured now, u_applied the input applied since y_{k-1}
 * (NULL: the one this filter returned last), u_prop the proposal to project (NULL: zeros),
 * x_oracle the true state to use in place of the estimate (NULL: the MHE's). Returns the
 * step's status; the input to apply and the rest are in auv_filter_output_of(f). */
int auv_filter_step(auv_filter *f, const double y[4], const double *u_applied,
                    const double *u_prop, const double *x_oracle);

/* The batched form: n_envs independent filters stepped in one call (ys, u_applied and u_prop
 * are n_envs x 4, row by row; u_applied may be NULL). Statuses are written to status. */
void auv_filter_step_many(auv_filter **filters, int n_envs, const double *ys,
                          const double *u_applied, const double *u_prop, int *status);

const auv_filter_output *auv_filter_output_of(const auv_filter *f);
/* The per-obstacle bounds of the last step (n of the map each). */
const double *auv_filter_e_h(const auv_filter *f);
const double *auv_filter_e_grad(const auv_filter *f);

/* Copy a filter's whole state (window, warm start, plan, counters) into buf of
 * auv_filter_state_size(f) bytes, and back into a filter with the same max_obstacles. */
long auv_filter_state_size(const auv_filter *f);
void auv_filter_save(const auv_filter *f, void *buf);
int auv_filter_load(auv_filter *f, const void *buf);

/* sizeof(auv_filter_output) and the library's problem key, for a binding's checks. */
long auv_filter_output_size(void);
const char *auv_filter_key(void);

#ifdef __cplusplus
}
#endif
#endif
