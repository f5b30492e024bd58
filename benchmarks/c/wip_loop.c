/* The headless closed loop of wip_core.fastloop in C, for benchmarks/bench_kernel.py.

   The same model and operations, written independently of numba: the paper's soft-surface
   equations (model 'paper', constant surface), the stick-slip RK4 with event location of
   wip_core.kernel, the paper's accelerometer, the inversion observer of
   wip_core.estimation.inversion_algebra (slip and stick hypotheses, the stick-layer bound and
   breakaway) and the discrete PID. The observed loop's errors are uniform relative errors on
   a2, the gyro and the encoder rate (paper_relative) from splitmix64: another generator than
   numpy's, so its trajectory is not the Python one draw for draw; the noise-free loop's is.

   Usage: wip_loop noise_free|observed DURATION CSV|- [NAME=VALUE ...]
   The parameters (zeta rho nu gamma z0 k1 k2 k3 dt h fall_limit error_bound A alpha
   alpha_dot beta beta_dot, the project's names) are read at run time, as the Python loop
   reads them: none is a compile-time constant the compiler could fold. Prints one JSON line: loop seconds, CSV seconds (the 26 columns of wip_core.loop.COLUMNS,
   shortest round-trip text like Python's repr), periods, the final state. */
#define _POSIX_C_SOURCE 200809L
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define MAX_EVENTS_PER_STEP 16
#define ROOT_TOL 1e-14
#define NCOL 26

static double ZETA = 10.0, RHO = 0.2, NU = 0.05, GAMMA = 1.0, Z0 = 0.0;
static double K1 = 1.7, K2 = 0.2, K3 = 0.02, DT = 0.1, H = 0.01, FALL = 1.2, BOUND = 0.003;
static double Y0[5] = {0.2385, 0.02, 0.0, 0.0, 0.5};

static int set_param(const char *arg) {
    static const char *names[] = {"zeta", "rho", "nu", "gamma", "z0", "k1", "k2", "k3", "dt",
                                  "h", "fall_limit", "error_bound", "A", "alpha", "alpha_dot",
                                  "beta", "beta_dot"};
    double *vars[] = {&ZETA, &RHO, &NU, &GAMMA, &Z0, &K1, &K2, &K3, &DT, &H, &FALL, &BOUND,
                      &Y0[0], &Y0[1], &Y0[2], &Y0[3], &Y0[4]};
    const char *eq = strchr(arg, '=');
    for (size_t k = 0; eq && k < sizeof names / sizeof *names; k++) {
        if (strlen(names[k]) == (size_t)(eq - arg) && !strncmp(arg, names[k], eq - arg)) {
            *vars[k] = strtod(eq + 1, NULL);
            return 1;
        }
    }
    fprintf(stderr, "wip_loop: unknown parameter %s\n", arg);
    return 0;
}

/* ---- the plant (wip_core.kernel) ---- */
static void slip_accel(double alpha, double a, double b, double u, double sigma, double z,
                       double *add, double *bdd) {
    double s = sin(alpha - z), c = cos(alpha - z);
    double r1 = GAMMA * sin(alpha) - 2.0 * RHO * u / ZETA;
    r1 -= RHO * s * b * b;
    double r2 = -GAMMA * sin(z) + ZETA * a * a * s + 2.0 * u / RHO - NU * sigma;
    double det = RHO * (2.0 + ZETA * s * s);
    *add = ((ZETA + 2.0) * RHO * r1 - RHO * c * r2) / det;
    *bdd = (r2 - ZETA * c * r1) / det;
}

static void stick_accel_and_force(double alpha, double a, double u, double z, double *add,
                                  double *f) {
    double s = sin(alpha - z), c = cos(alpha - z);
    *add = GAMMA * sin(alpha) - 2.0 * RHO * u / ZETA;
    *f = -GAMMA * sin(z) - (*add * c - a * a * s) * ZETA + 2.0 * u / RHO;
}

static void deriv(const double *y, int mode, double u, double *d) {
    double z = Z0, add, bdd;
    if (mode == 0 && NU > 0.0) {
        double f;
        stick_accel_and_force(y[1], y[2], u, z, &add, &f);
        d[0] = y[1]; d[1] = y[2]; d[2] = add; d[3] = 0.0; d[4] = 0.0;
        return;
    }
    slip_accel(y[1], y[2], y[4], u, (double)mode, z, &add, &bdd);
    d[0] = y[1]; d[1] = y[2]; d[2] = add; d[3] = y[4]; d[4] = bdd;
}

static void rk4(const double *y, double hs, int mode, double u, double *out) {
    double a[5], b[5], c[5], d[5], t[5];
    int j;
    double h2 = 0.5 * hs;
    deriv(y, mode, u, a);
    for (j = 0; j < 5; j++) t[j] = y[j] + h2 * a[j];
    deriv(t, mode, u, b);
    for (j = 0; j < 5; j++) t[j] = y[j] + h2 * b[j];
    deriv(t, mode, u, c);
    for (j = 0; j < 5; j++) t[j] = y[j] + hs * c[j];
    deriv(t, mode, u, d);
    double h6 = hs / 6.0;
    for (j = 0; j < 3; j++) out[j] = y[j] + h6 * (a[j] + 2.0 * b[j] + 2.0 * c[j] + d[j]);
    if (mode == 0 && NU > 0.0) {
        out[3] = y[3];
        out[4] = 0.0;
    } else {
        for (j = 3; j < 5; j++) out[j] = y[j] + h6 * (a[j] + 2.0 * b[j] + 2.0 * c[j] + d[j]);
    }
}

static double stuck_force(const double *y, double u) {
    double add, f;
    stick_accel_and_force(y[1], y[2], u, Z0, &add, &f);
    return f;
}

static int mode_at_rest(const double *y, double u) {
    double f = stuck_force(y, u);
    if (fabs(f) <= NU) return 0;
    return f > 0.0 ? 1 : -1;
}

static double event_fn(const double *y, int kind, int m, double u) {
    if (kind == 0) return m * y[4];
    return fabs(stuck_force(y, u)) - NU;
}

static double locate(const double *y0, double lo, double glo, double hi, double ghi, int kind,
                     int m, double u, double *out) {
    int side = 0, it;
    double theta = hi, g = ghi;
    int before = glo > 0.0;
    for (it = 0; it < 100; it++) {
        theta = (lo * ghi - hi * glo) / (ghi - glo);
        if (!(lo < theta && theta < hi)) theta = 0.5 * (lo + hi);
        rk4(y0, theta, m, u, out);
        g = event_fn(out, kind, m, u);
        if (g == 0.0 || hi - lo < ROOT_TOL * (1.0 + hi)) break;
        if ((g > 0.0) == (glo > 0.0)) {
            lo = theta; glo = g;
            if (side == -1) ghi *= 0.5;
            side = -1;
        } else {
            hi = theta; ghi = g;
            if (side == 1) glo *= 0.5;
            side = 1;
        }
    }
    if (g != 0.0 && (g > 0.0) == before && theta < hi) {
        theta = hi;
        rk4(y0, theta, m, u, out);
    }
    return theta;
}

static long counts[3];

static int step(double *y, int mode, double hs, double u) {
    double out[5], y0[5];
    double remaining = hs;
    int it, j, k;
    for (it = 0; it < MAX_EVENTS_PER_STEP; it++) {
        if (mode == 0) {
            int m = mode_at_rest(y, u);
            if (m != 0) { counts[1]++; mode = m; continue; }
            rk4(y, remaining, 0, u, out);
            double g1 = event_fn(out, 1, 0, u);
            if (g1 <= 0.0) { memcpy(y, out, sizeof out); return 0; }
            memcpy(y0, y, sizeof y0);
            double g0 = event_fn(y0, 1, 0, u);
            double theta = locate(y0, 0.0, g0, remaining, g1, 1, 0, u, out);
            memcpy(y, out, sizeof out);
            remaining -= theta;
            counts[1]++;
            mode = stuck_force(y, u) > 0.0 ? 1 : -1;
            if (remaining <= 0.0) return mode;
            continue;
        }
        rk4(y, remaining, mode, u, out);
        double g1 = mode * out[4];
        if (g1 >= 0.0 && !(g1 == 0.0 && y[4] != 0.0)) { memcpy(y, out, sizeof out); return mode; }
        memcpy(y0, y, sizeof y0);
        double g0 = mode * y0[4], lo = 0.0;
        if (g0 <= 0.0) {
            double t = remaining;
            int found = 0;
            for (k = 0; k < 40; k++) {
                t *= 0.5;
                rk4(y0, t, mode, u, out);
                if (mode * out[4] > 0.0) { found = 1; break; }
            }
            if (!found) {
                y[4] = 0.0;
                mode = mode_at_rest(y, u);
                if (mode != 0) {
                    rk4(y, remaining, 0, u, out);
                    memcpy(y, out, sizeof out);
                    return 0;
                }
                continue;
            }
            lo = t;
            g0 = mode * out[4];
        }
        double theta = locate(y0, lo, g0, remaining, g1, 0, mode, u, out);
        memcpy(y, out, sizeof out);
        y[4] = 0.0;
        remaining -= theta;
        counts[0]++;
        mode = mode_at_rest(y, u);
        if (mode != 0) counts[1]++;
        if (remaining <= 0.0) return mode;
    }
    counts[2]++;
    rk4(y, remaining, mode, u, out);
    for (j = 0; j < 5; j++) y[j] = out[j];
    if (mode == 0) y[4] = 0.0;
    return mode;
}

/* ---- the paper's accelerometer and the inversion (wip_core.estimation.inversion_algebra) ---- */
typedef struct { double a1, acc0, acc1, b1, z, target; } Par;

static void dyn_affine(int hyp, double alpha, const Par *p, double *d0, double *d1, double *e0,
                       double *e1) {
    if (hyp == 0 && NU > 0.0) {
        double a0, a1, f;
        stick_accel_and_force(alpha, p->a1, 0.0, p->z, &a0, &f);
        stick_accel_and_force(alpha, p->a1, 1.0, p->z, &a1, &f);
        *d0 = a0; *d1 = 0.0; *e0 = a1 - a0; *e1 = 0.0;
        return;
    }
    double a0, b0, a1, b1;
    slip_accel(alpha, p->a1, p->b1, 0.0, (double)hyp, p->z, &a0, &b0);
    slip_accel(alpha, p->a1, p->b1, 1.0, (double)hyp, p->z, &a1, &b1);
    *d0 = a0; *d1 = b0; *e0 = a1 - a0; *e1 = b1 - b0;
}

static void pq(int hyp, double alpha, const Par *p, double *p0, double *p1, double *q0,
               double *q1) {
    double d0, d1, e0, e1;
    dyn_affine(hyp, alpha, p, &d0, &d1, &e0, &e1);
    double m00 = cos(alpha), m01 = RHO * sin(p->z), m10 = sin(alpha) / RHO, m11 = cos(p->z);
    *p0 = GAMMA + m00 * d0 + m01 * d1 - p->acc0;
    *p1 = 0.0 + m10 * d0 + m11 * d1 - p->acc1;
    *q0 = m00 * e0 + m01 * e1;
    *q1 = m10 * e0 + m11 * e1;
}

static double torque_of(int hyp, double alpha, const Par *p) {
    double p0, p1, q0, q1;
    pq(hyp, alpha, p, &p0, &p1, &q0, &q1);
    double qq = q0 * q0 + q1 * q1;
    if (qq == 0.0) return NAN;
    return -(p0 * q0 + p1 * q1) / qq;
}

static double stick_force(double alpha, const Par *p) {
    double add, f;
    stick_accel_and_force(alpha, p->a1, torque_of(0, alpha, p), p->z, &add, &f);
    return f;
}

static double residual(int kind, int hyp, double alpha, const Par *p) {
    if (kind == 0) {
        double p0, p1, q0, q1;
        pq(hyp, alpha, p, &p0, &p1, &q0, &q1);
        return p0 * q1 - p1 * q0;
    }
    return stick_force(alpha, p) - p->target;
}

#define DSLOPE 1e-5
static double slope(int kind, int hyp, double x, const Par *p) {
    return (residual(kind, hyp, x + DSLOPE, p) - residual(kind, hyp, x - DSLOPE, p))
           / (2.0 * DSLOPE);
}

static double fval(int deriv_, int kind, int hyp, double x, const Par *p) {
    return deriv_ ? slope(kind, hyp, x, p) : residual(kind, hyp, x, p);
}

static double refine(int kind, int hyp, double lo, double glo, double hi, double ghi,
                     const Par *p, int deriv_) {
    int side = 0, it;
    double x = lo;
    for (it = 0; it < 200; it++) {
        x = (lo * ghi - hi * glo) / (ghi - glo);
        if (!(fmin(lo, hi) < x && x < fmax(lo, hi))) x = 0.5 * (lo + hi);
        double g = fval(deriv_, kind, hyp, x, p);
        if (g == 0.0 || fabs(hi - lo) < 4e-16 * (1.0 + fabs(x))) return x;
        if ((g > 0.0) == (glo > 0.0)) {
            lo = x; glo = g;
            if (side == -1) ghi *= 0.5;
            side = -1;
        } else {
            hi = x; ghi = g;
            if (side == 1) glo *= 0.5;
            side = 1;
        }
    }
    return x;
}

static int tangent_root(int kind, int hyp, double seed, double g0, const Par *p, double *root) {
    double sg = g0 > 0.0 ? 1.0 : -1.0;
    double d0 = sg * slope(kind, hyp, seed, p);
    double direction = d0 < 0.0 ? 1.0 : -1.0;
    double xp = seed, dp = d0, h = 1e-7;
    while (h < 0.05) {
        double x = seed + direction * h;
        double d = sg * slope(kind, hyp, x, p);
        if ((d > 0.0) != (dp > 0.0) || d == 0.0) {
            double xm = d == 0.0 ? x : refine(kind, hyp, xp, dp * sg, x, d * sg, p, 1);
            double gm = residual(kind, hyp, xm, p);
            double p0, p1, q0, q1;
            pq(hyp, xm, p, &p0, &p1, &q0, &q1);
            double scale = sqrt(q0 * q0 + q1 * q1) * (fabs(p->acc0) + fabs(p->acc1) + GAMMA);
            *root = xm;
            return fabs(gm) <= 1e-13 * scale;
        }
        xp = x; dp = d;
        h *= 2.0;
    }
    return 0;
}

/* 1 and the root nearest seed, or 0. */
static int nearest_root(int kind, int hyp, double seed, const Par *p, double *root) {
    double g0 = residual(kind, hyp, seed, p);
    if (g0 == 0.0) { *root = seed; return 1; }
    if (!isfinite(g0)) return 0;
    double xl = seed, gl = g0, xr = seed, gr = g0, h = 1e-7;
    int it;
    for (it = 0; it < 80; it++) {
        double nl = fmax(seed - h, -1.5), nr = fmin(seed + h, 1.5);
        double gnl = residual(kind, hyp, nl, p), gnr = residual(kind, hyp, nr, p);
        int left = isfinite(gnl) && (gnl == 0.0 || (gnl > 0.0) != (gl > 0.0));
        int right = isfinite(gnr) && (gnr == 0.0 || (gnr > 0.0) != (gr > 0.0));
        if (left || right) {
            double best = NAN;
            if (right) best = gnr == 0.0 ? nr : refine(kind, hyp, xr, gr, nr, gnr, p, 0);
            if (left) {
                double rl = gnl == 0.0 ? nl : refine(kind, hyp, xl, gl, nl, gnl, p, 0);
                if (!(fabs(best - seed) <= fabs(rl - seed))) best = rl;
            }
            *root = best;
            return 1;
        }
        if (nl <= -1.5 && nr >= 1.5) break;
        xl = nl; gl = gnl; xr = nr; gr = gnr;
        h *= 2.0;
    }
    return tangent_root(kind, hyp, seed, g0, p, root);
}

/* InversionObserver.solve: 1 with (alpha, u), or 0 (rejected). */
static int invert(int hyp, double seed, Par *p, double *alpha, double *u) {
    double a;
    if (hyp != 0) {
        if (!nearest_root(0, hyp, seed, p, &a)) return 0;
        *alpha = a;
        *u = torque_of(hyp, a, p);
        return isfinite(*u);
    }
    if (!nearest_root(0, 0, seed, p, &a)) return 0;
    double f = stick_force(a, p);
    if (fabs(f) <= NU * (1.0 + 1e-9) + 1e-12) {
        *alpha = a;
        *u = torque_of(0, a, p);
        return isfinite(*u);
    }
    double best = NAN, best_u = NAN, ab;
    p->target = copysign(NU, f);
    if (nearest_root(1, 0, a, p, &ab)) { best = ab; best_u = torque_of(0, ab, p); }
    for (int sigma = 1; sigma >= -1; sigma -= 2) {
        double as;
        if (nearest_root(0, sigma, seed, p, &as)) {
            double us = torque_of(sigma, as, p), add, fs;
            stick_accel_and_force(as, p->a1, us, p->z, &add, &fs);
            if (sigma * fs > NU && (isnan(best) || fabs(as - seed) < fabs(best - seed))) {
                best = as;
                best_u = us;
            }
        }
    }
    if (isnan(best)) return 0;
    *alpha = best;
    *u = best_u;
    return isfinite(best_u);
}

/* ---- noise, output ---- */
static uint64_t rng_state = 0x853c49e6748fea9bULL;
static double uniform(double lo, double hi) {
    uint64_t z = (rng_state += 0x9e3779b97f4a7c15ULL);
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    z ^= z >> 31;
    return lo + (hi - lo) * ((z >> 11) * 0x1.0p-53);
}

/* The shortest text that reads back as v (what repr does), written to buf. */
static int shortest(char *buf, double v) {
    if (isnan(v)) return sprintf(buf, "nan");
    if (isinf(v)) return sprintf(buf, v > 0 ? "inf" : "-inf");
    int n = 0;
    for (int prec = 15; prec <= 17; prec++) {
        n = sprintf(buf, "%.*g", prec, v);
        if (strtod(buf, NULL) == v) break;
    }
    if (!strpbrk(buf, ".e")) {           /* repr writes an integral float as 1.0 */
        strcpy(buf + n, ".0");
        n += 2;
    }
    return n;
}

static double now(void) {
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

int main(int argc, char **argv) {
    if (argc < 4) {
        fprintf(stderr, "usage: %s noise_free|observed DURATION CSV|- [NAME=VALUE ...]\n",
                argv[0]);
        return 2;
    }
    for (int k = 4; k < argc; k++)
        if (!set_param(argv[k])) return 2;
    int observed = strcmp(argv[1], "observed") == 0;
    long n = lround(atof(argv[2]) / DT);
    int nsub = (int)ceil(DT / H - 1e-9);
    double hs = DT / nsub;
    double *rows = malloc(sizeof(double) * NCOL * (n + 1));
    double y[5];
    memcpy(y, Y0, sizeof y);
    double t0 = now();
    double u_held = 0.0, a_ctrl = y[0], alpha_prev = 0.0, counted = 0.0, beta_prev = 0.0;
    int have_prev = 0, mode = y[4] == 0.0 ? mode_at_rest(y, 0.0) : (y[4] > 0.0 ? 1 : -1);
    double o_alpha = y[1], o_alpha_dot = y[2], o_A = y[0], o_u = 0.0, o_t = 0.0;
    double o_beta = y[3], o_beta_dot = y[4];
    int o_have = 0;
    long i, rows_n = 0;
    Par par = {0};
    for (i = 0; i <= n; i++) {
        double t = i * DT, add, bdd, f;
        if (mode == 0 && NU > 0.0) {
            stick_accel_and_force(y[1], y[2], u_held, Z0, &add, &f);
            bdd = 0.0;
        } else {
            slip_accel(y[1], y[2], y[4], u_held, (double)mode, Z0, &add, &bdd);
        }
        double acc0 = GAMMA + cos(y[1]) * add + RHO * sin(Z0) * bdd;
        double acc1 = 0.0 + sin(y[1]) / RHO * add + cos(Z0) * bdd;
        counted = i == 0 ? y[3] : counted + (y[3] - beta_prev);
        beta_prev = y[3];
        double gyro = y[2], a0 = acc0, a1 = acc1, angle = counted, b1 = y[4];
        double e[5] = {0, 0, 0, 0, 0};
        if (observed) {
            for (int k = 0; k < 5; k++) e[k] = uniform(-BOUND, BOUND);
            gyro = y[2] * (1.0 + e[0]);
            a0 = GAMMA + (acc0 - GAMMA) * (1.0 + e[1]);
            b1 = y[4] * (1.0 + e[4]);
        }
        double ea, ead, eu, eA, eb, ebd;
        int valid = 1;
        if (!observed) {
            ea = y[1]; ead = y[2]; eu = u_held; eA = y[0]; eb = y[3]; ebd = y[4];
        } else {
            int hyp = NU <= 0.0 ? 1 : (fabs(b1) <= 0.0 ? 0 : (b1 > 0.0 ? 1 : -1));
            double seed = o_have ? o_alpha + 0.5 * (t - o_t) * (o_alpha_dot + gyro) : o_alpha;
            double al, uh;
            par.a1 = gyro; par.acc0 = a0; par.acc1 = a1; par.b1 = b1; par.z = Z0;
            valid = invert(hyp, seed, &par, &al, &uh);
            if (valid) {
                o_A = o_have ? o_A + 0.5 * (t - o_t) * (o_alpha + al) : o_A;
                o_have = 1; o_t = t; o_alpha = al; o_alpha_dot = gyro; o_u = uh;
                o_beta = angle; o_beta_dot = b1;
            }
            ea = o_alpha; ead = o_alpha_dot; eu = o_u; eA = o_A; eb = o_beta; ebd = o_beta_dot;
        }
        double u = u_held;
        if (valid) {
            if (have_prev) a_ctrl += 0.5 * DT * (alpha_prev + ea);
            alpha_prev = ea;
            have_prev = 1;
            u = K1 * ea + K2 * ead + K3 * a_ctrl;
        }
        double *r = rows + NCOL * i;
        double row[NCOL] = {t, y[0], y[1], y[2], y[3], y[4], u, mode, ea, ead, a_ctrl, eu, eA,
                            eb, ebd, valid, NAN, u_held, gyro, a0, a1, angle, b1, 0, NAN, 0};
        memcpy(r, row, sizeof row);
        rows_n = i + 1;
        if (!(fabs(y[1]) <= FALL) || !isfinite(y[0] + y[2] + y[3] + y[4])) break;
        if (i == n) break;
        if (i == 0 && y[4] == 0.0 && NU > 0.0) mode = mode_at_rest(y, u);
        for (int k = 0; k < nsub; k++) mode = step(y, mode, hs, u);
        u_held = u;
    }
    double t1 = now(), t2 = t1;
    if (strcmp(argv[3], "-")) {
        FILE *fh = fopen(argv[3], "w");
        char line[NCOL * 32], *q;
        static const int is_int[NCOL] = {[7] = 1, [15] = 1, [23] = 1, [25] = 1};
        fputs("t,A,alpha,alpha_dot,beta,beta_dot,u,contact,alpha_obs,alpha_dot_obs,A_obs,u_obs,"
              "A_est,beta_obs,beta_dot_obs,obs_valid,alpha_std,u_held,gyro,accel_0,accel_1,"
              "encoder_angle,encoder_velocity,slip,slip_statistic,slip_injected\n", fh);
        for (i = 0; i < rows_n; i++) {
            q = line;
            for (int j = 0; j < NCOL; j++) {
                double v = rows[NCOL * i + j];
                if (j) *q++ = ',';
                q += is_int[j] ? sprintf(q, "%ld", (long)v) : shortest(q, v);
            }
            *q++ = '\n';
            fwrite(line, 1, q - line, fh);
        }
        fclose(fh);
        t2 = now();
    }
    printf("{\"loop_s\": %.9g, \"csv_s\": %.9g, \"rows\": %ld, \"substeps\": %ld, "
           "\"y\": [%.17g, %.17g, %.17g, %.17g, %.17g], \"stops\": %ld, \"breakaways\": %ld}\n",
           t1 - t0, t2 - t1, rows_n, (rows_n - 1) * nsub, y[0], y[1], y[2], y[3], y[4],
           counts[0], counts[1]);
    free(rows);
    return 0;
}
