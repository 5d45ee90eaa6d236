/*
 * The per-iteration work of the solver's Newton iteration, compiled (docs/model.md §4-§9).
 *
 * Plain C99, no Python C API: acbb_ros/model/kernel.py loads it with ctypes and passes
 * numpy arrays as pointers. The numpy code in ball_equations.py and solver.py is the
 * reference; every function here is a transcription of one of its parts, in the same
 * order of operations where that is cheap, so that the two agree to rounding:
 *
 *   acbb_linearise        BallEquations.linearise (the analytic Jacobian)
 *   acbb_residual         BallEquations.residual (values only)
 *   acbb_condense_balls   solver._condense_balls
 *   acbb_condense_ring    solver._condense and solver._to_ring_pair
 *   acbb_solve_ring       the ridge-regularised 5x5 ring solve of BearingModel._newton
 *   acbb_invert_ring      the phase table's compliance K^-1 (BearingModel._build_phase_table)
 *   acbb_phase_start      BearingModel._phase_start from its _PhaseTable (the reference start)
 *   acbb_newton           BearingModel._newton's iteration for a whole batch, every element
 *                         to its end: the free-ball centring at zero speed, the
 *                         linearisation, both condensations, the ring solve, the steps,
 *                         the convergence sizes, the residual-only check of the undamped
 *                         step (BearingModel._verify_step) and the damped update.
 *
 * Build: setup.py (a setuptools extension, -std=c99 -O3: strict ISO C, so no contraction
 * into fused multiply-adds that numpy does not do; never -ffast-math, the code tests NaN).
 *
 * Array layout (C order, float64), as in the numpy code: per-ball vectors (2, B, N) with
 * the component first, per-ball 2x2 matrices (2, 2, B, N), per-contact pairs (2, B, N)
 * (inner, outer), normals (2 components, 2 contacts, B, N), ring maps T (B, 5, 2, N),
 * ring vectors (B, 5), ring matrices (B, 5, 5). Flags are uint8.
 */

#include <math.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* The per-ball functions, inlined into the Newton loop where the compiler allows forcing it:
 * ~4 % of a replay's kernel time (measured), the balls' independent work then overlaps. */
#if defined(__GNUC__)
#define ACBB_BALL_FUNCTION __attribute__((always_inline)) static inline
#else
#define ACBB_BALL_FUNCTION static inline
#endif

/* Largest degree of the K(cos a) tables (hertz._TABLE_DEGREE is 10). */
#define ACBB_MAX_DEGREE 15
#define ACBB_RING 5

/* Everything fixed per model (one bearing and its options), filled by kernel.py. */
typedef struct {
    double inner_free;               /* r_i - D/2 [m] */
    double outer_free;               /* r_o - D/2 [m] */
    double diameter_ratio;           /* gamma' = D / Dm */
    double centrifugal;              /* F_c / omega_m^2 [kg m] */
    double gyro;                     /* gyro coefficient [kg m] */
    double centre_distance;          /* A0 [m]: a ball with |A| < A0 has room */
    double open_stiffness;           /* the open contact's weak spring [N/m] */
    double force_tolerance;          /* [N] */
    double relative_force_tolerance; /* of the largest contact force */
    double inverse_length_tolerance; /* 1 / LENGTH_TOLERANCE [1/m] */
    double ring_tolerance_scale[ACBB_RING]; /* 1 / tolerance per ring DOF */
    double ridge;                    /* RING_MATRIX_RIDGE */
    int64_t degree;                  /* of the tables */
    int64_t verify;                  /* VERIFY_LAST_STEP */
    double value[2][ACBB_MAX_DEGREE + 1]; /* K(t), t = 2c - 1, lowest power first (i, o) */
    double slope[2][ACBB_MAX_DEGREE + 1]; /* dK/dc, lowest power first */
} acbb_model;

/* sizeof(acbb_model), for kernel.py to check its ctypes mirror against. */
size_t acbb_model_size(void) { return sizeof(acbb_model); }

/* SHA-256 of this file, which setup.py passes in when it builds the library: kernel.py
 * refuses a library built from another source than the one beside it (a stale build). */
#ifndef ACBB_KERNEL_SOURCE_SHA256
#define ACBB_KERNEL_SOURCE_SHA256 ""
#endif
const char *acbb_kernel_source(void) { return ACBB_KERNEL_SOURCE_SHA256; }

/* Version of the calling convention below; kernel.py refuses a library of another. */
int acbb_kernel_version(void) { return 3; }

/* Max |v| that propagates NaN, like numpy.maximum.reduce (fmax would drop it). */
static inline double largest(double current, double value)
{
    double size = fabs(value);
    return (size > current || isnan(size)) ? size : current;
}

static inline double nan_max(double a, double b)
{
    return (b > a || isnan(b)) ? b : a;
}

/*
 * |(x, y)| as sqrt(x^2 + y^2): the lengths here (ball-to-groove distances and groove-centre
 * distances, ~1e-4 to 1 m) are far from where squaring over- or underflows (|x| beyond
 * ~1e154 or below ~1e-154), where hypot's scaling matters; in range the two differ by at
 * most an ulp. hypot took ~10 % of a replay's kernel time (glibc's is exact to 1 ulp by
 * careful splitting).
 */
static inline double length(double x, double y)
{
    return sqrt(x * x + y * y);
}

/*
 * K and dK/dc of both contacts at t = 2c - 1 by Horner's rule, the four series side by
 * side (independent chains: their latencies overlap). The slope's top coefficient is 0
 * (it has one degree less), so its chain starts exactly where a shorter one would.
 */
static inline void tables(const acbb_model *model, const double t[2], double value[2],
                          double slope[2])
{
    const int64_t top = model->degree;
    double v0 = model->value[0][top], v1 = model->value[1][top];
    double s0 = model->slope[0][top], s1 = model->slope[1][top];
    for (int64_t power = top - 1; power >= 0; --power) {
        v0 = v0 * t[0] + model->value[0][power];
        v1 = v1 * t[1] + model->value[1][power];
        s0 = s0 * t[0] + model->slope[0][power];
        s1 = s1 * t[1] + model->slope[1][power];
    }
    value[0] = v0;
    value[1] = v1;
    slope[0] = s0;
    slope[1] = s1;
}

/* K of both contacts (the value series of tables()). */
static inline void table_values(const acbb_model *model, const double t[2], double value[2])
{
    const int64_t top = model->degree;
    double v0 = model->value[0][top], v1 = model->value[1][top];
    for (int64_t power = top - 1; power >= 0; --power) {
        v0 = v0 * t[0] + model->value[0][power];
        v1 = v1 * t[1] + model->value[1][power];
    }
    value[0] = v0;
    value[1] = v1;
}

/* One ball's linearisation (BallLinearisation), scalars. Index [i][j] = row, column. */
typedef struct {
    double residual[2];
    double reaction[2];
    double residual_x[2][2];
    double residual_a[2][2];
    double reaction_x[2][2];
    double reaction_a[2][2];
    double deflection[2];
    double normal[2][2]; /* [component][contact] */
    double load[2];
} ball_linearisation;

/*
 * BallEquations.linearise for one ball at X = (xr, xz), A = (ar, az), omega^2.
 * `closed_path`: whether numpy takes its "every contact closed" branch (the whole
 * batch closed); the two branches differ only in rounding, kept for agreement.
 */
ACBB_BALL_FUNCTION void linearise_ball(const acbb_model *model, double xr, double xz,
                                       double ar, double az, double omega_sq,
                                       ball_linearisation *out)
{
    double w[2][2] = {{ar - xr, xr}, {az - xz, xz}}; /* [component][contact] */
    double jac[2][2][2];                            /* [contact][row][column] */
    double n[2][2], m_rho[2][2];
    const double free_length[2] = {model->inner_free, model->outer_free};
    double inv_rho[2], delta_of[2], t[2], stiffness_of[2], slope_of[2];
    for (int k = 0; k < 2; ++k) {
        const double rho = length(w[0][k], w[1][k]);
        inv_rho[k] = 1 / rho;
        n[0][k] = w[0][k] * inv_rho[k];
        n[1][k] = w[1][k] * inv_rho[k];
        delta_of[k] = rho - free_length[k];
        t[k] = 2 * n[0][k] - 1;
    }
    tables(model, t, stiffness_of, slope_of);
    for (int k = 0; k < 2; ++k) {
        const double c = n[0][k], s = n[1][k], delta = delta_of[k];
        const double stiffness = stiffness_of[k], stiffness_slope = slope_of[k];
        double q, q_rho, d15;
        if (delta > 0) {
            double root = sqrt(delta);
            d15 = delta * root;
            q = stiffness * d15;
            q_rho = (1.5 * root) * stiffness;
        } else {
            d15 = delta * 0.0;
            q = model->open_stiffness * delta;
            q_rho = model->open_stiffness;
        }
        double q_a = (-s * d15) * stiffness_slope;
        double m[2] = {-s, c};
        m_rho[0][k] = m[0] * inv_rho[k];
        m_rho[1][k] = m[1] * inv_rho[k];
        double nk[2] = {c, s};
        for (int i = 0; i < 2; ++i) {
            double along = q_a * nk[i] + q * m[i];
            for (int j = 0; j < 2; ++j) {
                jac[k][i][j] = q_rho * (nk[i] * nk[j]) + along * m_rho[j][k];
            }
        }
        out->deflection[k] = delta;
        out->load[k] = q;
        out->normal[0][k] = c;
        out->normal[1][k] = s;
    }
    double force[2][2]; /* [component][contact] */
    for (int i = 0; i < 2; ++i) {
        for (int k = 0; k < 2; ++k) {
            force[i][k] = out->load[k] * n[i][k];
        }
        out->residual[i] = force[i][1] - force[i][0];
        out->reaction[i] = force[i][0];
    }
    double d_inner[2][2], d_outer[2][2];
    for (int i = 0; i < 2; ++i) {
        for (int j = 0; j < 2; ++j) {
            out->reaction_a[i][j] = jac[0][i][j];
            out->reaction_x[i][j] = -jac[0][i][j];
            d_inner[i][j] = -jac[0][i][j];
            d_outer[i][j] = jac[1][i][j];
        }
    }
    if (omega_sq != 0 && (model->centrifugal != 0 || model->gyro != 0)) {
        /* BallEquations._kinematic_terms with kinematics.outer_control_orbit. */
        double ci = n[0][0], co = n[0][1], si = n[1][0], so = n[1][1];
        double g = model->diameter_ratio;
        double cos_d = ci * co + si * so;
        double sin_d = si * co - ci * so;
        double inverse = 1 / (1 + cos_d);
        double orbit = (1 - g * ci) * inverse;
        double turn = orbit * sin_d;
        double orbit_i = (g * si + turn) * inverse;
        double orbit_o = -turn * inverse;
        double a = model->centrifugal * omega_sq;
        double b = -model->gyro * omega_sq / g;
        double orbit_sq = orbit * orbit;
        double b_so = (2 * b) * so;
        double u[2] = {a - b_so * so, b_so * co};
        out->residual[0] -= orbit_sq * u[0];
        out->residual[1] -= orbit_sq * u[1];
        double two_orbit = 2 * orbit;
        double slopes[2][2]; /* [component][contact] */
        for (int i = 0; i < 2; ++i) {
            slopes[i][0] = (two_orbit * orbit_i) * u[i];
            slopes[i][1] = (two_orbit * orbit_o) * u[i];
        }
        double turn_b = (2 * b) * orbit_sq;
        slopes[0][1] -= turn_b * (2 * so * co);
        slopes[1][1] += turn_b * (co - so) * (co + so);
        for (int i = 0; i < 2; ++i) {
            for (int j = 0; j < 2; ++j) {
                d_inner[i][j] -= slopes[i][0] * m_rho[j][0];
                d_outer[i][j] -= slopes[i][1] * m_rho[j][1];
            }
        }
    }
    for (int i = 0; i < 2; ++i) {
        for (int j = 0; j < 2; ++j) {
            out->residual_x[i][j] = d_outer[i][j] - d_inner[i][j];
            out->residual_a[i][j] = d_inner[i][j];
        }
    }
}

/* One ball's condensation (_condense_balls): w_g, M_a, S and r*. */
typedef struct {
    double w_g[2];
    double m_a[2][2];
    double stiffness[2][2];
    double reaction[2];
} ball_condensation;

ACBB_BALL_FUNCTION void condense_ball(const ball_linearisation *lin, int resting,
                                      ball_condensation *out)
{
    double a = lin->residual_x[0][0], b = lin->residual_x[0][1];
    double c = lin->residual_x[1][0], d = lin->residual_x[1][1];
    double rhs[2][3];
    for (int i = 0; i < 2; ++i) {
        rhs[i][0] = lin->residual[i];
        rhs[i][1] = lin->residual_a[i][0];
        rhs[i][2] = lin->residual_a[i][1];
    }
    double determinant = a * d - b * c;
    if (resting && determinant == 0) {
        determinant = INFINITY;
    }
    double solved[2][3];
    for (int col = 0; col < 3; ++col) {
        solved[0][col] = (d * rhs[0][col] - b * rhs[1][col]) / determinant;
        solved[1][col] = (a * rhs[1][col] - c * rhs[0][col]) / determinant;
    }
    for (int i = 0; i < 2; ++i) {
        double reduced[3];
        for (int col = 0; col < 3; ++col) {
            reduced[col] = lin->reaction_x[i][0] * solved[0][col]
                           + lin->reaction_x[i][1] * solved[1][col];
        }
        out->w_g[i] = solved[i][0];
        out->m_a[i][0] = solved[i][1];
        out->m_a[i][1] = solved[i][2];
        out->stiffness[i][0] = lin->reaction_a[i][0] - reduced[1];
        out->stiffness[i][1] = lin->reaction_a[i][1] - reduced[2];
        out->reaction[i] = lin->reaction[i] - reduced[0];
    }
}

/* One ball's values (BallEquations.residual): E, r, deflections, loads, normals. */
typedef struct {
    double residual[2];
    double reaction[2];
    double deflection[2];
    double load[2];
    double normal[2][2]; /* [component][contact] */
} ball_values;

ACBB_BALL_FUNCTION void residual_ball(const acbb_model *model, double xr, double xz,
                                      double ar, double az, double omega_sq, ball_values *out)
{
    double w[2][2] = {{ar - xr, xr}, {az - xz, xz}};
    const double free_length[2] = {model->inner_free, model->outer_free};
    double force[2][2], t[2], stiffness[2];
    for (int k = 0; k < 2; ++k) {
        const double rho = length(w[0][k], w[1][k]);
        out->normal[0][k] = w[0][k] / rho;
        out->normal[1][k] = w[1][k] / rho;
        out->deflection[k] = rho - free_length[k];
        t[k] = 2 * out->normal[0][k] - 1;
    }
    table_values(model, t, stiffness);
    for (int k = 0; k < 2; ++k) {
        const double delta = out->deflection[k];
        const double q = delta > 0 ? stiffness[k] * delta * sqrt(delta)
                                   : model->open_stiffness * delta;
        out->load[k] = q;
        force[0][k] = q * out->normal[0][k];
        force[1][k] = q * out->normal[1][k];
    }
    for (int i = 0; i < 2; ++i) {
        out->residual[i] = force[i][1] - force[i][0];
        out->reaction[i] = force[i][0];
    }
    if (omega_sq != 0 && (model->centrifugal != 0 || model->gyro != 0)) {
        double ci = out->normal[0][0], co = out->normal[0][1];
        double si = out->normal[1][0], so = out->normal[1][1];
        double g = model->diameter_ratio;
        double orbit = (1 - g * ci) / (1 + ci * co + si * so);
        double a_scale = model->centrifugal * omega_sq;
        double b_so = (-2 * model->gyro * omega_sq / g) * so;
        double orbit_sq = orbit * orbit;
        out->residual[0] -= orbit_sq * (a_scale - b_so * so);
        out->residual[1] -= orbit_sq * (b_so * co);
    }
}

/* --- the stages on arrays, for the tests against the numpy code ------------------------- */

/*
 * BallEquations.linearise over M balls: x, a (2, M), omega_sq (M). Outputs in the numpy
 * layout: residual, reaction, deflection, load (2, M); the four Jacobian blocks
 * (2, 2, M); normal (2, 2, M).
 */
void acbb_linearise(const acbb_model *model, int64_t count, const double *x, const double *a,
                    const double *omega_sq, double *residual, double *reaction,
                    double *residual_x, double *residual_a, double *reaction_x,
                    double *reaction_a, double *deflection, double *normal, double *load)
{
    for (int64_t e = 0; e < count; ++e) {
        ball_linearisation lin;
        linearise_ball(model, x[e], x[count + e], a[e], a[count + e], omega_sq[e], &lin);
        for (int i = 0; i < 2; ++i) {
            residual[i * count + e] = lin.residual[i];
            reaction[i * count + e] = lin.reaction[i];
            deflection[i * count + e] = lin.deflection[i];
            load[i * count + e] = lin.load[i];
            for (int j = 0; j < 2; ++j) {
                int64_t at = (2 * i + j) * count + e;
                residual_x[at] = lin.residual_x[i][j];
                residual_a[at] = lin.residual_a[i][j];
                reaction_x[at] = lin.reaction_x[i][j];
                reaction_a[at] = lin.reaction_a[i][j];
                normal[at] = lin.normal[i][j];
            }
        }
    }
}

/* BallEquations.residual over M balls; outputs residual, reaction, deflection, load (2, M),
 * normal (2, 2, M). */
void acbb_residual(const acbb_model *model, int64_t count, const double *x, const double *a,
                   const double *omega_sq, double *residual, double *reaction,
                   double *deflection, double *load, double *normal)
{
    for (int64_t e = 0; e < count; ++e) {
        ball_values values;
        residual_ball(model, x[e], x[count + e], a[e], a[count + e], omega_sq[e], &values);
        for (int i = 0; i < 2; ++i) {
            residual[i * count + e] = values.residual[i];
            reaction[i * count + e] = values.reaction[i];
            deflection[i * count + e] = values.deflection[i];
            load[i * count + e] = values.load[i];
            normal[(2 * i) * count + e] = values.normal[i][0];
            normal[(2 * i + 1) * count + e] = values.normal[i][1];
        }
    }
}

/* _condense_balls over M balls, from the linearisation's arrays (layout of acbb_linearise):
 * outputs w_g (2, M), m_a (2, 2, M), stiffness (2, 2, M), reduced reaction r* (2, M). */
void acbb_condense_balls(int64_t count, int64_t resting, const double *residual,
                         const double *reaction, const double *residual_x,
                         const double *residual_a, const double *reaction_x,
                         const double *reaction_a, double *w_g, double *m_a, double *stiffness,
                         double *reduced)
{
    for (int64_t e = 0; e < count; ++e) {
        ball_linearisation lin;
        ball_condensation out;
        for (int i = 0; i < 2; ++i) {
            lin.residual[i] = residual[i * count + e];
            lin.reaction[i] = reaction[i * count + e];
            for (int j = 0; j < 2; ++j) {
                int64_t at = (2 * i + j) * count + e;
                lin.residual_x[i][j] = residual_x[at];
                lin.residual_a[i][j] = residual_a[at];
                lin.reaction_x[i][j] = reaction_x[at];
                lin.reaction_a[i][j] = reaction_a[at];
            }
        }
        condense_ball(&lin, (int)resting, &out);
        for (int i = 0; i < 2; ++i) {
            w_g[i * count + e] = out.w_g[i];
            reduced[i * count + e] = out.reaction[i];
            for (int j = 0; j < 2; ++j) {
                m_a[(2 * i + j) * count + e] = out.m_a[i][j];
                stiffness[(2 * i + j) * count + e] = out.stiffness[i][j];
            }
        }
    }
}

/* Add ball j's T_j S_j T_j^T to k (5x5) and T_j r, T_j r* to total, rhs (5). */
static inline void ring_add(const double *maps, int64_t balls, int64_t j, double s[2][2],
                            const double r[2], const double r_star[2], double *k, double *total,
                            double *rhs)
{
    double t[ACBB_RING][2];
    for (int row = 0; row < ACBB_RING; ++row) {
        t[row][0] = maps[(2 * row) * balls + j];
        t[row][1] = maps[(2 * row + 1) * balls + j];
    }
    for (int row = 0; row < ACBB_RING; ++row) {
        double ts0 = t[row][0] * s[0][0] + t[row][1] * s[1][0];
        double ts1 = t[row][0] * s[0][1] + t[row][1] * s[1][1];
        for (int col = 0; col < ACBB_RING; ++col) {
            k[ACBB_RING * row + col] += ts0 * t[col][0] + ts1 * t[col][1];
        }
        total[row] += t[row][0] * r[0] + t[row][1] * r[1];
        rhs[row] += t[row][0] * r_star[0] + t[row][1] * r_star[1];
    }
}

/* _condense and _to_ring_pair: k (B, 5, 5), total and rhs (B, 5) of maps (B, 5, 2, N),
 * ball stiffnesses (2, 2, B, N) and two reaction fields (2, B, N). */
void acbb_condense_ring(int64_t batch, int64_t balls, const double *maps,
                        const double *stiffness, const double *reaction, const double *reduced,
                        double *k, double *total, double *rhs)
{
    int64_t size = batch * balls;
    for (int64_t b = 0; b < batch; ++b) {
        double *kb = k + ACBB_RING * ACBB_RING * b;
        memset(kb, 0, sizeof(double) * ACBB_RING * ACBB_RING);
        memset(total + ACBB_RING * b, 0, sizeof(double) * ACBB_RING);
        memset(rhs + ACBB_RING * b, 0, sizeof(double) * ACBB_RING);
        const double *mb = maps + (int64_t)ACBB_RING * 2 * balls * b;
        for (int64_t j = 0; j < balls; ++j) {
            int64_t e = b * balls + j;
            double s[2][2] = {{stiffness[e], stiffness[size + e]},
                              {stiffness[2 * size + e], stiffness[3 * size + e]}};
            double r[2] = {reaction[e], reaction[size + e]};
            double r_star[2] = {reduced[e], reduced[size + e]};
            ring_add(mb, balls, j, s, r, r_star, kb, total + ACBB_RING * b,
                     rhs + ACBB_RING * b);
        }
    }
}

/*
 * LU with partial pivoting of a 5x5, in place (LAPACK's dgetrf, which numpy's solve and inv
 * call, takes the same pivots): U on and above the diagonal, the multipliers of L below it,
 * order[row] the original row now at row. Returns 1 where a pivot is exactly zero (singular).
 */
static int factor_ring(double a[ACBB_RING][ACBB_RING], int order[ACBB_RING])
{
    for (int row = 0; row < ACBB_RING; ++row) {
        order[row] = row;
    }
    for (int col = 0; col < ACBB_RING; ++col) {
        int pivot = col;
        double best = fabs(a[col][col]);
        for (int row = col + 1; row < ACBB_RING; ++row) {
            if (fabs(a[row][col]) > best) {
                best = fabs(a[row][col]);
                pivot = row;
            }
        }
        if (best == 0) {
            return 1;
        }
        if (pivot != col) {
            for (int m = 0; m < ACBB_RING; ++m) {
                double swap = a[col][m];
                a[col][m] = a[pivot][m];
                a[pivot][m] = swap;
            }
            int swap = order[col];
            order[col] = order[pivot];
            order[pivot] = swap;
        }
        double reciprocal = 1 / a[col][col];
        for (int row = col + 1; row < ACBB_RING; ++row) {
            double factor = a[row][col] * reciprocal;
            for (int m = col + 1; m < ACBB_RING; ++m) {
                a[row][m] -= factor * a[col][m];
            }
            a[row][col] = factor;
        }
    }
    return 0;
}

/* x = A^-1 b from factor_ring's L, U and order: forward through L, then back through U. */
static void substitute_ring(double a[ACBB_RING][ACBB_RING], const int order[ACBB_RING],
                            const double b[ACBB_RING], double x[ACBB_RING])
{
    for (int row = 0; row < ACBB_RING; ++row) {
        double value = b[order[row]];
        for (int m = 0; m < row; ++m) {
            value -= a[row][m] * x[m];
        }
        x[row] = value;
    }
    for (int row = ACBB_RING - 1; row >= 0; --row) {
        double value = x[row];
        for (int m = row + 1; m < ACBB_RING; ++m) {
            value -= a[row][m] * x[m];
        }
        x[row] = value / a[row][row];
    }
}

/*
 * Solve (k + ridge) du = rhs, 5x5, by factor_ring and substitute_ring (LAPACK's dgesv does
 * the same). Returns 0, or 1 with du NaN where a pivot is exactly zero (singular).
 */
static int solve_ring(const double *matrix, const double *rhs, double *du)
{
    double a[ACBB_RING][ACBB_RING];
    int order[ACBB_RING];
    for (int row = 0; row < ACBB_RING; ++row) {
        for (int col = 0; col < ACBB_RING; ++col) {
            a[row][col] = matrix[ACBB_RING * row + col];
        }
    }
    if (factor_ring(a, order)) {
        for (int row = 0; row < ACBB_RING; ++row) {
            du[row] = NAN;
        }
        return 1;
    }
    substitute_ring(a, order, rhs, du);
    return 0;
}

/* The ridge-regularised ring solve of _newton for a batch: du (B, 5); NaN where singular. */
void acbb_solve_ring(int64_t batch, double ridge, const double *k, const double *rhs,
                     double *du)
{
    for (int64_t b = 0; b < batch; ++b) {
        const double *kb = k + ACBB_RING * ACBB_RING * b;
        double matrix[ACBB_RING * ACBB_RING];
        double scale = 0;
        for (int i = 0; i < ACBB_RING; ++i) {
            scale = largest(scale, kb[6 * i]);
        }
        for (int i = 0; i < ACBB_RING * ACBB_RING; ++i) {
            matrix[i] = kb[i] + scale * (i % 6 == 0 ? ridge : 0.0);
        }
        solve_ring(matrix, rhs + ACBB_RING * b, du + ACBB_RING * b);
    }
}

/*
 * The inverse of each of `count` 5x5 matrices k (count, 5, 5): factor_ring once, then
 * substitute_ring for each unit vector (LAPACK's dgesv, which numpy's inv calls, does the
 * same). A matrix with an exactly zero pivot (singular: dgesv's info > 0) gives zeros, as
 * _build_phase_table's numpy fallback does.
 */
void acbb_invert_ring(int64_t count, const double *k, double *inverse)
{
    for (int64_t b = 0; b < count; ++b) {
        const double *kb = k + ACBB_RING * ACBB_RING * b;
        double *out = inverse + ACBB_RING * ACBB_RING * b;
        double a[ACBB_RING][ACBB_RING];
        int order[ACBB_RING];
        for (int row = 0; row < ACBB_RING; ++row) {
            for (int col = 0; col < ACBB_RING; ++col) {
                a[row][col] = kb[ACBB_RING * row + col];
            }
        }
        if (factor_ring(a, order)) {
            memset(out, 0, sizeof(double) * ACBB_RING * ACBB_RING);
            continue;
        }
        for (int col = 0; col < ACBB_RING; ++col) {
            double unit[ACBB_RING] = {0}, x[ACBB_RING];
            unit[col] = 1.0;
            substitute_ring(a, order, unit, x);
            for (int row = 0; row < ACBB_RING; ++row) {
                out[ACBB_RING * row + col] = x[row];
            }
        }
    }
}

/* Status codes of acbb_newton, those of solver._newton (_CONVERGED, ...). */
enum { CODE_CONVERGED = 0, CODE_MAX_ITERATIONS = 1, CODE_NON_FINITE = 2, CODE_SINGULAR = 3 };

/* What one element's evaluation keeps of each ball. */
typedef struct {
    double groove[2];
    double w_g[2]; /* then the step dX */
    double m_a[2][2];
    double stiffness[2][2];
    double normal[2][2];
    double deflection[2];
    double load[2];
    int free_ball;
} ball_state;

/* The solve's inputs and outputs, and the scratch of one element (acbb_newton). */
typedef struct {
    const acbb_model *model;
    int64_t balls;
    const double *maps;    /* the element's T (5, 2, N) */
    const double *offsets; /* (2, B, N) and the element's first ball */
    int64_t size, first;
    const double *load;    /* (5,) */
    double omega_sq;
    int centring, resting, ring_free, fixed_ring;
    ball_state *state;     /* (N,) */
    ball_values *trial;    /* (N,) */
} element;

/* Groove-centre distances A = A0 + T^T u of ball j. */
static inline void grooves_of(const element *el, int64_t j, const double *u, double groove[2])
{
    for (int i = 0; i < 2; ++i) {
        double value = 0;
        for (int row = 0; row < ACBB_RING; ++row) {
            value += u[row] * el->maps[(2 * row + i) * el->balls + j];
        }
        groove[i] = el->offsets[i * el->size + el->first + j] + value;
    }
}

/*
 * One Newton evaluation of one element at X (x, stride `size`) and u: the balls into
 * el->state, the Newton matrix k, the reaction total, the ring step du, the ball steps
 * (in state[j].w_g), and the sizes. Returns the ball step's largest component.
 */
static double evaluate(const element *el, double *x, const double *u, double *k, double *total,
                       double *du, double *ring_norm, double *force_scale, double *step_size,
                       double *residual_size)
{
    const acbb_model *model = el->model;
    const int64_t balls = el->balls, size = el->size;
    double rhs[ACBB_RING] = {0};
    memset(k, 0, sizeof(double) * ACBB_RING * ACBB_RING);
    memset(total, 0, sizeof(double) * ACBB_RING);
    double largest_reaction = 0, largest_residual = 0;
    for (int64_t j = 0; j < balls; ++j) {
        ball_state *ball = el->state + j;
        double *xr = x + j, *xz = x + size + j;
        grooves_of(el, j, u, ball->groove);
        ball->free_ball = 0;
        if (el->centring
            && length(ball->groove[0], ball->groove[1]) < model->centre_distance) {
            const double scale = model->outer_free / model->centre_distance;
            *xr = scale * ball->groove[0];
            *xz = scale * ball->groove[1];
            ball->free_ball = 1;
        }
        ball_linearisation lin;
        ball_condensation cond;
        linearise_ball(model, *xr, *xz, ball->groove[0], ball->groove[1], el->omega_sq, &lin);
        if (ball->free_ball) { /* exactly nothing from a ball with room (the true law) */
            lin.residual[0] = lin.residual[1] = 0;
            lin.reaction[0] = lin.reaction[1] = 0;
            memset(&cond, 0, sizeof(cond));
        } else {
            condense_ball(&lin, el->resting, &cond);
        }
        ring_add(el->maps, balls, j, cond.stiffness, lin.reaction, cond.reaction, k, total, rhs);
        largest_reaction = largest(largest(largest_reaction, lin.reaction[0]), lin.reaction[1]);
        largest_residual = largest(largest(largest_residual, lin.residual[0]), lin.residual[1]);
        memcpy(ball->w_g, cond.w_g, sizeof(ball->w_g));
        memcpy(ball->m_a, cond.m_a, sizeof(ball->m_a));
        memcpy(ball->stiffness, cond.stiffness, sizeof(ball->stiffness));
        memcpy(ball->normal, lin.normal, sizeof(ball->normal));
        memcpy(ball->deflection, lin.deflection, sizeof(ball->deflection));
        memcpy(ball->load, lin.load, sizeof(ball->load));
    }
    /* The ring: its residual and its step. */
    *force_scale = nan_max(model->force_tolerance,
                           model->relative_force_tolerance * largest_reaction);
    double squares = 0;
    for (int row = 0; row < ACBB_RING; ++row) {
        const double residual = el->load[row] - total[row];
        squares += residual * residual;
    }
    *ring_norm = sqrt(squares);
    if (el->ring_free) {
        double matrix[ACBB_RING * ACBB_RING], right[ACBB_RING];
        double scale = 0;
        for (int i = 0; i < ACBB_RING; ++i) {
            scale = largest(scale, k[6 * i]);
        }
        for (int i = 0; i < ACBB_RING * ACBB_RING; ++i) {
            matrix[i] = k[i] + scale * (i % 6 == 0 ? model->ridge : 0.0);
        }
        for (int row = 0; row < ACBB_RING; ++row) {
            right[row] = el->load[row] - rhs[row];
        }
        solve_ring(matrix, right, du);
    } else {
        memset(du, 0, sizeof(double) * ACBB_RING);
    }
    /* The ball steps: dX = -(w_g + M_a dA), d delta = n . dw. */
    double ball_step = 0;
    for (int64_t j = 0; j < balls; ++j) {
        ball_state *ball = el->state + j;
        double dg[2] = {0, 0};
        for (int i = 0; i < 2; ++i) {
            for (int row = 0; row < ACBB_RING; ++row) {
                dg[i] += du[row] * el->maps[(2 * row + i) * balls + j];
            }
        }
        double step[2];
        for (int i = 0; i < 2; ++i) {
            step[i] = -(ball->w_g[i] + (ball->m_a[i][0] * dg[0] + ball->m_a[i][1] * dg[1]));
            ball->w_g[i] = step[i];
        }
        const double inner = ball->normal[0][0] * (dg[0] - step[0])
                             + ball->normal[1][0] * (dg[1] - step[1]);
        const double outer = ball->normal[0][1] * step[0] + ball->normal[1][1] * step[1];
        ball_step = largest(largest(largest(largest(ball_step, step[0]), step[1]), inner), outer);
    }
    /* Convergence: every criterion scaled to 1 at its tolerance. */
    *step_size = ball_step * model->inverse_length_tolerance;
    *residual_size = largest_residual / *force_scale;
    if (!el->fixed_ring) {
        double ring_step = 0;
        for (int row = 0; row < ACBB_RING; ++row) {
            ring_step = largest(ring_step, du[row] * model->ring_tolerance_scale[row]);
        }
        *step_size = nan_max(*step_size, ring_step);
        *residual_size = nan_max(*residual_size,
                                 el->ring_free ? *ring_norm / *force_scale : 0.0);
    }
    return ball_step;
}

/*
 * The residual-only check after the undamped step (BearingModel._verify_step): whether
 * X + dX, u + du is within the force tolerances; its values are left in el->trial and
 * u_new, total_new, norm_new.
 */
static int verify(const element *el, const double *x, const double *u, const double *du,
                  double force_scale, double *u_new, double *total_new, double *norm_new)
{
    const acbb_model *model = el->model;
    const int64_t balls = el->balls, size = el->size;
    for (int row = 0; row < ACBB_RING; ++row) {
        u_new[row] = u[row] + du[row];
        total_new[row] = 0;
    }
    double largest_new = 0;
    for (int64_t j = 0; j < balls; ++j) {
        const ball_state *ball = el->state + j;
        ball_values *values = el->trial + j;
        double groove[2];
        grooves_of(el, j, u_new, groove);
        residual_ball(model, x[j] + ball->w_g[0], x[size + j] + ball->w_g[1], groove[0],
                      groove[1], el->omega_sq, values);
        if (el->centring && length(groove[0], groove[1]) < model->centre_distance) {
            values->residual[0] = values->residual[1] = 0;
            values->reaction[0] = values->reaction[1] = 0;
        }
        for (int row = 0; row < ACBB_RING; ++row) {
            total_new[row] += el->maps[(2 * row) * balls + j] * values->reaction[0]
                              + el->maps[(2 * row + 1) * balls + j] * values->reaction[1];
        }
        largest_new = largest(largest(largest_new, values->residual[0]), values->residual[1]);
    }
    double squares = 0;
    for (int row = 0; row < ACBB_RING; ++row) {
        const double residual = el->load[row] - total_new[row];
        squares += residual * residual;
    }
    *norm_new = sqrt(squares);
    double size_new = largest_new / force_scale;
    if (el->ring_free) {
        size_new = nan_max(size_new, *norm_new / force_scale);
    }
    return size_new <= 1;
}

/*
 * BearingModel._newton for a batch of B elements of N balls, each iterated on its own
 * (the elements are independent: the batch's active set only skips finished ones).
 *
 * Inputs: x (2, B, N) the placed ball unknowns and u (B, 5) the ring, updated in place to
 * each element's final state (the last state where out of iterations); offsets (2, B, N)
 * A_j0; maps (B, 5, 2, N); load (B, 5), or (5,) with load_stride 0; omega_sq (B,), or (1,)
 * with omega_stride 0; still (B,) uint8 or NULL: the elements at zero speed, whose balls
 * with room are centred (_centre_free_balls) and carry nothing; resting: whether any
 * element is still (_condense_balls); fixed_ring: no ring step at all; pinned (B,) uint8
 * or NULL: elements whose ring is not stepped (zero load); ball_cap_scale 1 / caps.ball
 * and ring_cap_scale (5,) 1 / the ring caps; max_iterations.
 *
 * Outputs, per element that finished (converged or stopped): codes (B,) int8 (all),
 * evaluations (B,) int64 (all: iterations and residual-only checks), stiffness (B, 5, 5)
 * without the balls with an open contact, residual_norm (B,), reaction (B, 5), the contact
 * angles atan2(s, c) and loads max(Q, 0) (2, B, N) (inner, outer), deflection (2, B, N),
 * sensitivity (B, N, 2, 2) = -M_a or NULL. An element out of iterations keeps the values
 * these arrays had (code CODE_MAX_ITERATIONS).
 *
 * Returns 0, or -1 if out of memory (nothing is then computed).
 */
int acbb_newton(const acbb_model *model, int64_t batch, int64_t balls, double *x, double *u,
                const double *offsets, const double *maps, const double *load,
                int64_t load_stride, const double *omega_sq, int64_t omega_stride,
                const uint8_t *still, int64_t resting, int64_t fixed_ring,
                const uint8_t *pinned, double ball_cap_scale, const double *ring_cap_scale,
                int64_t max_iterations, int8_t *codes, int64_t *evaluations, double *stiffness,
                double *residual_norm, double *reaction, double *contact_angle,
                double *contact_load, double *deflection, double *sensitivity)
{
    const int64_t size = batch * balls;
    const size_t count = (size_t)(balls > 0 ? balls : 1);
    ball_state *state = malloc(sizeof(ball_state) * count);
    ball_values *trial = malloc(sizeof(ball_values) * count);
    if (state == NULL || trial == NULL) {
        free(state);
        free(trial);
        return -1;
    }
    element el;
    el.model = model;
    el.balls = balls;
    el.offsets = offsets;
    el.size = size;
    el.resting = (int)resting;
    el.fixed_ring = (int)fixed_ring;
    el.state = state;
    el.trial = trial;
    for (int64_t b = 0; b < batch; ++b) {
        double *xb = x + b * balls; /* component stride `size` */
        double *ub = u + ACBB_RING * b;
        el.maps = maps + (int64_t)ACBB_RING * 2 * balls * b;
        el.first = b * balls;
        el.load = load + load_stride * b;
        el.omega_sq = omega_sq[omega_stride * b];
        el.centring = still != NULL && still[b];
        el.ring_free = !fixed_ring && !(pinned != NULL && pinned[b]);
        double k[ACBB_RING * ACBB_RING], total[ACBB_RING], du[ACBB_RING];
        double ring_norm = 0, force_scale = 0, step_size = 0, residual_size = 0;
        int64_t checks = 0, iteration = 0;
        int code = CODE_MAX_ITERATIONS, verified = 0;
        double u_new[ACBB_RING], total_new[ACBB_RING], norm_new = 0;
        for (iteration = 1; iteration <= max_iterations; ++iteration) {
            const double ball_step = evaluate(&el, xb, ub, k, total, du, &ring_norm,
                                              &force_scale, &step_size, &residual_size);
            if (step_size <= 1 && residual_size <= 1) {
                code = CODE_CONVERGED;
                break;
            }
            if (!isfinite(step_size + residual_size)) {
                int finite = 1;
                for (int row = 0; row < ACBB_RING; ++row) {
                    finite &= isfinite(du[row]) != 0;
                }
                code = finite ? CODE_NON_FINITE : CODE_SINGULAR;
                break;
            }
            if (step_size <= 1 && model->verify) {
                /* Within the length tolerances, not yet the force tolerances: check the
                 * residual after the undamped step; if it passes, that is the solution. */
                ++checks;
                if (verify(&el, xb, ub, du, force_scale, u_new, total_new, &norm_new)) {
                    code = CODE_CONVERGED;
                    verified = 1;
                    break;
                }
            }
            /* The step factor min(1, cap / |step|) over the ring and ball caps. */
            double limit_ring = 0;
            for (int row = 0; row < ACBB_RING; ++row) {
                limit_ring = largest(limit_ring, du[row] * ring_cap_scale[row]);
            }
            const double factor = 1 / nan_max(nan_max(ball_step * ball_cap_scale, limit_ring),
                                              1.0);
            for (int row = 0; row < ACBB_RING; ++row) {
                ub[row] += factor * du[row];
            }
            for (int64_t j = 0; j < balls; ++j) {
                xb[j] += factor * state[j].w_g[0];
                xb[size + j] += factor * state[j].w_g[1];
            }
        }
        codes[b] = (int8_t)code;
        if (code == CODE_MAX_ITERATIONS) {
            evaluations[b] = max_iterations + checks;
            continue;
        }
        evaluations[b] = iteration + checks;
        /* The Newton matrix without the balls that have an open contact (their weak
         * spring's), evaluated where the iteration stopped (_closed_stiffness). */
        double *kb = stiffness + ACBB_RING * ACBB_RING * b;
        memcpy(kb, k, sizeof(k));
        int some_open = 0;
        for (int64_t j = 0; j < balls; ++j) {
            const double *d = state[j].deflection;
            some_open |= (d[0] < d[1] ? d[0] : d[1]) <= 0;
        }
        if (some_open) {
            double spare_total[ACBB_RING], spare_rhs[ACBB_RING];
            const double nothing[2] = {0, 0};
            memset(kb, 0, sizeof(k));
            for (int64_t j = 0; j < balls; ++j) {
                const double *d = state[j].deflection;
                if ((d[0] < d[1] ? d[0] : d[1]) > 0) {
                    ring_add(el.maps, balls, j, state[j].stiffness, nothing, nothing, kb,
                             spare_total, spare_rhs);
                }
            }
        }
        residual_norm[b] = verified ? norm_new : ring_norm;
        for (int row = 0; row < ACBB_RING; ++row) {
            reaction[ACBB_RING * b + row] = verified ? total_new[row] : total[row];
            if (verified) {
                ub[row] = u_new[row];
            }
        }
        for (int64_t j = 0; j < balls; ++j) {
            const int64_t e = b * balls + j;
            const ball_state *ball = state + j;
            const ball_values *values = trial + j;
            if (verified) {
                xb[j] += ball->w_g[0];
                xb[size + j] += ball->w_g[1];
            }
            for (int c = 0; c < 2; ++c) {
                const double cosine = verified ? values->normal[0][c] : ball->normal[0][c];
                const double sine = verified ? values->normal[1][c] : ball->normal[1][c];
                const double q = verified ? values->load[c] : ball->load[c];
                contact_angle[c * size + e] = atan2(sine, cosine);
                contact_load[c * size + e] = q > 0 ? q : (isnan(q) ? q : 0.0);
                deflection[c * size + e] = verified ? values->deflection[c] : ball->deflection[c];
            }
            if (sensitivity != NULL) {
                double *out = sensitivity + 4 * e;
                for (int i = 0; i < 2; ++i) {
                    for (int c = 0; c < 2; ++c) {
                        out[2 * i + c] = -ball->m_a[i][c];
                    }
                }
            }
        }
    }
    free(state);
    free(trial);
    return 0;
}

/* --- the reference start (BearingModel._phase_start) ------------------------------------- */

/* The phase table's interpolation at one cage angle and its linear load correction:
 * the ring (5,) and the ball states by slot (N, 4). The correction of the nearest row:
 * du = K^-1 dF, and by slot dX = (dX/dA) T^T du with the row's maps T (5, 2, N) and ball
 * sensitivities dX/dA (N, 2, 2) (numpy multiplies dF by the product of the three, made
 * once per table: the same to rounding). */
static void phase_row(int64_t rows, const double *phase, const double *ring,
                      const double *balls, const double *compliance, const double *maps,
                      const double *sensitivity, const double *table_load, int64_t count,
                      double pitch, double cage, const double *load, int correct,
                      double *ring_out, double *slots_out, double *turns_out)
{
    const double turns = floor(cage / pitch);
    const double at = cage - turns * pitch;
    /* searchsorted(phase, at, 'right') - 1, clipped to [0, rows - 2]. */
    int64_t low = 0, high = rows;
    while (low < high) {
        const int64_t middle = low + (high - low) / 2;
        if (phase[middle] <= at) {
            low = middle + 1;
        } else {
            high = middle;
        }
    }
    int64_t lower = low - 1;
    lower = lower < 0 ? 0 : (lower > rows - 2 ? rows - 2 : lower);
    const int64_t upper = lower + 1;
    const double weight = (at - phase[lower]) / (phase[upper] - phase[lower]);
    for (int k = 0; k < ACBB_RING; ++k) {
        const double a = ring[ACBB_RING * lower + k], b = ring[ACBB_RING * upper + k];
        ring_out[k] = a + weight * (b - a);
    }
    for (int64_t i = 0; i < 4 * count; ++i) {
        const double a = balls[4 * count * lower + i], b = balls[4 * count * upper + i];
        slots_out[i] = a + weight * (b - a);
    }
    if (correct) {
        const int64_t nearest = weight < 0.5 ? lower : upper;
        double change[ACBB_RING];
        for (int k = 0; k < ACBB_RING; ++k) {
            change[k] = load[k] - table_load[k];
        }
        const double *c = compliance + ACBB_RING * ACBB_RING * nearest;
        double du[ACBB_RING];
        for (int k = 0; k < ACBB_RING; ++k) {
            double value = c[ACBB_RING * k] * change[0];
            for (int l = 1; l < ACBB_RING; ++l) {
                value += c[ACBB_RING * k + l] * change[l];
            }
            du[k] = value;
            ring_out[k] += value;
        }
        const double *t = maps + ACBB_RING * 2 * count * nearest; /* (5, 2, N) */
        const double *m = sensitivity + 4 * count * nearest;      /* (N, 2, 2) */
        for (int64_t j = 0; j < count; ++j) {
            double groove[2];
            for (int i = 0; i < 2; ++i) {
                double value = t[i * count + j] * du[0];
                for (int k = 1; k < ACBB_RING; ++k) {
                    value += t[(2 * k + i) * count + j] * du[k];
                }
                groove[i] = value;
            }
            for (int i = 0; i < 2; ++i) {
                const double *row = m + 4 * j + 2 * i;
                slots_out[4 * j + i] += row[0] * groove[0] + row[1] * groove[1];
            }
        }
    }
    *turns_out = turns;
}

/* (j + m) mod n for any integer m, in [0, n). */
static inline int64_t slot_of(int64_t j, int64_t m, int64_t n)
{
    int64_t slot = (j + m) % n;
    return slot < 0 ? slot + n : slot;
}

/*
 * BearingModel._phase_start from its _PhaseTable: rows M + 2 of phase (M + 2,), ring
 * (M + 2, 5), balls (M + 2, N, 4) by slot, compliance (M + 2, 5, 5), maps (M + 2, 5, 2, N)
 * and sensitivity (M + 2, N, 2, 2) by slot, table_load (5,); T steps at cage angles (T,)
 * with loads (T, 5) or (5,) (load_stride 5 or 0); correct: whether any load differs from
 * the table's (numpy's test, for the whole call); the anchor (has_anchor): its cage
 * angle, load (5,), displacement (5,) and ball states (N, 4), and the scale limit; offsets
 * (2, T, N) and maps (T, 5, 2, N) of the steps; the free lengths. Writes ring (T, 5) and
 * balls (T, N, 4). Returns 0, or -1 if out of memory.
 */
int acbb_phase_start(int64_t rows, const double *phase, const double *ring, const double *balls,
                     const double *compliance, const double *table_maps,
                     const double *sensitivity, const double *table_load,
                     int64_t steps, int64_t count, double pitch, const double *cage,
                     const double *loads, int64_t load_stride, int64_t correct,
                     int64_t has_anchor, double anchor_cage, const double *anchor_load,
                     const double *anchor_displacement, const double *anchor_balls,
                     double scale_limit, const double *offsets, const double *maps,
                     double inner_free, double outer_free, double *ring_out, double *balls_out)
{
    double *scratch = malloc(sizeof(double) * (size_t)(8 * (count > 0 ? count : 1)));
    if (scratch == NULL) {
        return -1;
    }
    double *slots = scratch, *base_slots = scratch + 4 * count;
    double base_ring[ACBB_RING], along[ACBB_RING], size = 0, anchor_turns = 0;
    if (has_anchor) {
        phase_row(rows, phase, ring, balls, compliance, table_maps, sensitivity, table_load,
                  count, pitch, anchor_cage, anchor_load, (int)correct, base_ring, base_slots,
                  &anchor_turns);
        for (int k = 0; k < ACBB_RING; ++k) {
            along[k] = anchor_load[k] - table_load[k];
            size += along[k] * along[k];
        }
    }
    const int64_t size_steps = steps * count;
    for (int64_t t = 0; t < steps; ++t) {
        double *rt = ring_out + ACBB_RING * t;
        double turns;
        const double *load = loads + load_stride * t;
        phase_row(rows, phase, ring, balls, compliance, table_maps, sensitivity, table_load,
                  count, pitch, cage[t], load, (int)correct, rt, slots, &turns);
        if (has_anchor) {
            /* The second-order part the linear step misses, from the anchor, scaled by the
             * square of the step's load change along the anchor's. */
            double scale = 1.0;
            if (size > 0) {
                double reach = 0;
                for (int k = 0; k < ACBB_RING; ++k) {
                    reach += (load[k] - table_load[k]) * along[k];
                }
                reach /= size;
                reach = reach < -scale_limit ? -scale_limit
                                             : (reach > scale_limit ? scale_limit : reach);
                scale = reach * reach;
            }
            for (int k = 0; k < ACBB_RING; ++k) {
                rt[k] += scale * (anchor_displacement[k] - base_ring[k]);
            }
            for (int64_t j = 0; j < count; ++j) {
                const int64_t slot = slot_of(j, (int64_t)anchor_turns, count);
                for (int i = 0; i < 2; ++i) {
                    slots[4 * slot + i] += scale * (anchor_balls[4 * j + i] - base_slots[4 * slot + i]);
                }
            }
        }
        /* Ball j sits at slot j + m; its deflections follow from the geometry. */
        const double *mt = maps + (int64_t)ACBB_RING * 2 * count * t;
        for (int64_t j = 0; j < count; ++j) {
            const double *from = slots + 4 * slot_of(j, (int64_t)turns, count);
            double *to = balls_out + 4 * (count * t + j);
            to[0] = from[0];
            to[1] = from[1];
            double groove[2];
            for (int i = 0; i < 2; ++i) {
                double value = 0;
                for (int row = 0; row < ACBB_RING; ++row) {
                    value += rt[row] * mt[(2 * row + i) * count + j];
                }
                groove[i] = offsets[i * size_steps + count * t + j] + value;
            }
            to[2] = length(groove[0] - to[0], groove[1] - to[1]) - inner_free;
            to[3] = length(to[0], to[1]) - outer_free;
        }
    }
    free(scratch);
    return 0;
}
