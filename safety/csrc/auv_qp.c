/* DAQP as the Python package's daqp.solve calls it (safety/rti.py's QP solver). */
#include <string.h>

#include "api.h"
#include "auv_filter_internal.h"

int auv_qp_solve(auv_arena *arena, int n, int m, int ms, double *H, double *f, double *A,
                 double *bupper, double *blower, int *sense, const double *lam0, double *x,
                 double *lam, int *iterations) {
    DAQPProblem qp;
    memset(&qp, 0, sizeof qp);
    qp.n = n, qp.m = m, qp.ms = ms;
    qp.H = H, qp.f = f, qp.A = A, qp.bupper = bupper, qp.blower = blower;
    memset(sense, 0, sizeof(int) * (size_t)m);
    qp.sense = sense;
    /* daqp.solve(..., dual_start=lam0): the working set from the multipliers' signs */
    if (lam0) daqp_dual_init_active(&qp, (c_float *)lam0);
    DAQPResult res;
    memset(&res, 0, sizeof res);
    res.x = x, res.lam = lam;
    auv_arena_use(arena); /* DAQP allocates its workspace from the filter's buffer */
    daqp_quadprog(&res, &qp, NULL);
    auv_arena_use(NULL);
    *iterations = res.iter;
    return res.exitflag;
}
