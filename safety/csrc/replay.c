/* Replay a recorded closed loop through the filter and check it against the Python step.
 *
 *     ./replay replay.dat
 *
 * replay.dat (written by `auv-safe export-c`) holds the map, the goal, the first measurement
 * and, per step, the measurement y, the input applied since the last step, the proposal and
 * the input the Python filter returned. Every step's input must agree within 1e-8 of tau_max
 * per axis, and no QP may have allocated memory; exit status 0 if so, 1 if not, 2 on a bad
 * file. Prints the largest difference and the step's time (median, largest). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "auv_filter.h"

#define TOLERANCE 1e-8

static int read_doubles(FILE *in, double *out, int n) {
    for (int i = 0; i < n; i++)
        if (fscanf(in, "%lf", &out[i]) != 1) return 0;
    return 1;
}

static int compare(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

int main(int argc, char **argv) {
    if (argc != 2) {
        fprintf(stderr, "usage: %s replay.dat\n", argv[0]);
        return 2;
    }
    FILE *in = fopen(argv[1], "r");
    if (!in) {
        perror(argv[1]);
        return 2;
    }
    char key[128], method[64];
    int steps, n;
    double y0[4], goal[3], heading, heading_weight;
    if (fscanf(in, "auv-filter-replay 1 %127s %63s %d %d", key, method, &steps, &n) != 4 ||
        !read_doubles(in, y0, 4) || !read_doubles(in, goal, 3) ||
        !read_doubles(in, &heading, 1) || !read_doubles(in, &heading_weight, 1) || n < 0 ||
        steps < 0) {
        fprintf(stderr, "%s: not a replay file\n", argv[1]);
        return 2;
    }
    if (strcmp(key, auv_filter_key()) != 0)
        fprintf(stderr, "note: recorded for library %s, this one is %s\n", key, auv_filter_key());
    double *centers = malloc(sizeof(double) * 3 * (size_t)(n + 1));
    double *radii = malloc(sizeof(double) * (size_t)(n + 1));
    double *times = malloc(sizeof(double) * (size_t)(steps + 1));
    if (!centers || !radii || !times || !read_doubles(in, centers, 3 * n) ||
        !read_doubles(in, radii, n)) {
        fprintf(stderr, "%s: bad map\n", argv[1]);
        return 2;
    }
    auv_filter *f = auv_filter_create(n);
    if (!f || auv_filter_reset(f, y0, goal, heading, heading_weight, n, centers, radii) != 0) {
        fprintf(stderr, "could not create the filter\n");
        return 2;
    }
    const auv_filter_output *out = auv_filter_output_of(f);
    double worst = 0.0;
    int worst_step = -1, failed = 0;
    for (int k = 0; k < steps; k++) {
        double row[16];
        if (!read_doubles(in, row, 16)) {
            fprintf(stderr, "%s: step %d is missing\n", argv[1], k);
            return 2;
        }
        auv_filter_step(f, row, row + 4, row + 8, NULL);
        times[k] = out->step_time;
        for (int i = 0; i < 4; i++) {
            double d = fabs(out->tau[i] - row[12 + i]) / AF_TAU_MAX[i];
            if (d > worst) worst = d, worst_step = k;
            if (!(d <= TOLERANCE)) failed = 1;
        }
    }
    fclose(in);
    qsort(times, (size_t)steps, sizeof(double), compare);
    printf("%s filter, %d steps, %d obstacles: largest |tau - tau_python| / tau_max = %.3g "
           "(step %d), tolerance %.0e\n",
           method, steps, n, worst, worst_step, TOLERANCE);
    if (steps)
        printf("step time: median %.1f us, largest %.1f us; QP memory used %ld of %ld bytes, "
               "%ld allocations outside it\n",
               1e6 * times[steps / 2], 1e6 * times[steps - 1], out->arena_high_water,
               (long)AF_ARENA_BYTES, out->alloc_fallbacks);
    if (out->alloc_fallbacks) failed = 1;
    auv_filter_destroy(f);
    free(centers), free(radii), free(times);
    puts(failed ? "FAIL" : "PASS");
    return failed ? 1 : 0;
}
