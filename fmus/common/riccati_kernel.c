/* The scheduled horizon's batched Riccati solve (fmus/common/riccati.py,
 * solve_scheduled_batch) compiled: the same DOP853 (fmus/common/dop853.py, members with steps
 * of their own), the same right-hand side (riccati.py, _rhs_pair) and the same time warp, one
 * member after the other, with no Python between the stages. fmus/common/kernel.py loads it and
 * says what it is; without it the Python integration runs. C99, with libm and pthreads only.
 *
 * Member k integrates warped time sigma from 0 to m (segment j is [j, j + 1]; the absolute time
 * is s = end - (sigma - j) length, clamped to [lo, hi] strictly inside the segment) both
 * players' normalised P_i from their terminal values: -dP_i/dt = N_i + N_i' + c_i Q_i with
 * N_i = (Acl' + P_i F_i / 2) P_i, Acl = A - F_A P_A - F_D P_D, c_D = alpha(s), c_A = 1 - c_D,
 * alpha clamped to [0, 1]. alpha(s) is a piecewise Chebyshev table the caller built and verified
 * from the schedule (kernel.py, schedule_table).
 */
#include <cpuid.h>
#include <math.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>

#define EXPORT __attribute__((visibility("default")))
/* every step of the integration is inlined into the two builds of a member's integration below
 * (member_base, member_avx2): one for any x86-64, one for processors with AVX2 and FMA */
#define INLINE static inline __attribute__((always_inline))
#define STAGES 12
#define TK_MAX_THREADS 64

static const double C_[STAGES] = {
    0.0, 0.05260015195876773, 0.0789002279381516, 0.1183503419072274, 0.2816496580927726,
    0.3333333333333333, 0.25, 0.3076923076923077, 0.6512820512820513, 0.6, 0.8571428571428571, 1.0};
static const double A_[STAGES][STAGES] = {
    {0},
    {0.05260015195876773},
    {0.0197250569845379, 0.0591751709536137},
    {0.02958758547680685, 0.0, 0.08876275643042054},
    {0.2413651341592667, 0.0, -0.8845494793282861, 0.924834003261792},
    {0.037037037037037035, 0.0, 0.0, 0.17082860872947386, 0.12546768756682242},
    {0.037109375, 0.0, 0.0, 0.17025221101954405, 0.06021653898045596, -0.017578125},
    {0.03709200011850479, 0.0, 0.0, 0.17038392571223998, 0.10726203044637328,
     -0.015319437748624402, 0.008273789163814023},
    {0.6241109587160757, 0.0, 0.0, -3.3608926294469414, -0.868219346841726, 27.59209969944671,
     20.154067550477894, -43.48988418106996},
    {0.47766253643826434, 0.0, 0.0, -2.4881146199716677, -0.590290826836843, 21.230051448181193,
     15.279233632882423, -33.28821096898486, -0.020331201708508627},
    {-0.9371424300859873, 0.0, 0.0, 5.186372428844064, 1.0914373489967295, -8.149787010746927,
     -18.52006565999696, 22.739487099350505, 2.4936055526796523, -3.0467644718982196},
    {2.273310147516538, 0.0, 0.0, -10.53449546673725, -2.0008720582248625, -17.9589318631188,
     27.94888452941996, -2.8589982771350235, -8.87285693353063, 12.360567175794303,
     0.6433927460157636}};
static const double B_[STAGES] = {
    0.054293734116568765, 0.0, 0.0, 0.0, 0.0, 4.450312892752409, 1.8915178993145003,
    -5.801203960010585, 0.3111643669578199, -0.1521609496625161, 0.20136540080403034,
    0.04471061572777259};
static const double E3_[STAGES] = {
    -0.18980075407240762, 0.0, 0.0, 0.0, 0.0, 4.450312892752409, 1.8915178993145003,
    -5.801203960010585, -0.4226823213237919, -0.1521609496625161, 0.20136540080403034,
    0.02265179219836082};
static const double E5_[STAGES] = {
    0.01312004499419488, 0.0, 0.0, 0.0, 0.0, -1.2251564463762044, -0.4957589496572502,
    1.6643771824549864, -0.35032884874997366, 0.3341791187130175, 0.08192320648511571,
    -0.022355307863886294};

/* what a member's integration ended with (kernel.py names them) */
enum { TK_OK = 0, TK_DIVERGED = 1, TK_STEP_TOO_SMALL = 2, TK_TOO_MANY_STEPS = 3, TK_NO_MEMORY = 4, TK_BAD_TABLE = 5 };

typedef struct {
    int n;
    const double *A, *F, *Q;         /* (n, n); (2, n, n); (2, n, n) */
    int pieces;                      /* the schedule's table */
    const double *knots;             /* pieces + 1, ascending */
    const long *offsets;             /* pieces + 1: piece p's coefficients are [offsets[p], offsets[p + 1]) */
    const double *coeffs;
} Problem;

INLINE double alpha_at(const Problem *p, double s) {
    int lo = 0, hi = p->pieces - 1;
    while (lo < hi) { /* the last piece whose left knot is <= s */
        int mid = (lo + hi + 1) / 2;
        if (p->knots[mid] <= s) lo = mid; else hi = mid - 1;
    }
    double a = p->knots[lo], b = p->knots[lo + 1];
    double x = (2.0 * s - a - b) / (b - a);
    if (x < -1.0) x = -1.0;
    if (x > 1.0) x = 1.0;
    const double *c = p->coeffs + p->offsets[lo];
    long m = p->offsets[lo + 1] - p->offsets[lo];
    double b1 = 0.0, b2 = 0.0; /* Clenshaw */
    for (long k = m - 1; k >= 1; k--) {
        double t = 2.0 * x * b1 - b2 + c[k];
        b2 = b1;
        b1 = t;
    }
    double v = x * b1 - b2 + c[0];
    return v < 0.0 ? 0.0 : (v > 1.0 ? 1.0 : v);
}

/* -dP/dt at (P_A, P_D) = y, times the segment's length (the warp), into d (work on the stack:
 * no pointer into it can alias the inputs, so the products stay in registers; n is at most
 * kernel.py's MAX_N, 4 n^2 doubles) */
INLINE void rhs_of(const int n, const Problem *p, double cA, double cD, double scale, const double *restrict y,
                   double *restrict d) {
    const int nn = n * n;
    const double *restrict A = p->A, *restrict Fm = p->F, *restrict Qm = p->Q;
    double G[2 * nn], Cm[nn], H[nn], N[nn];
    for (int q = 0; q < 2; q++) { /* G_q = P_q F_q */
        const double *P = y + q * nn, *F = Fm + q * nn;
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                double s = 0.0;
                for (int k = 0; k < n; k++) s += P[i * n + k] * F[k * n + j];
                G[q * nn + i * n + j] = s;
            }
    }
    for (int i = 0; i < n; i++) /* Acl' = A' - G_A - G_D */
        for (int j = 0; j < n; j++) Cm[i * n + j] = A[j * n + i] - G[i * n + j] - G[nn + i * n + j];
    for (int q = 0; q < 2; q++) {
        const double *P = y + q * nn, *Q = Qm + q * nn;
        const double c = q ? cD : cA;
        for (int i = 0; i < nn; i++) H[i] = Cm[i] + 0.5 * G[q * nn + i];
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                double s = 0.0;
                for (int k = 0; k < n; k++) s += H[i * n + k] * P[k * n + j];
                N[i * n + j] = s;
            }
        double *D = d + q * nn;
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) D[i * n + j] = (N[i * n + j] + N[j * n + i] + c * Q[i * n + j]) * scale;
    }
}

/* the right-hand side compiled for the vehicle's six states (the loops unrolled), and for any n */
INLINE void rhs6(const Problem *p, double cA, double cD, double scale, const double *y, double *d) {
    rhs_of(6, p, cA, cD, scale, y, d);
}

INLINE void rhs_any(const Problem *p, double cA, double cD, double scale, const double *y, double *d) {
    rhs_of(p->n, p, cA, cD, scale, y, d);
}

INLINE void rhs(const Problem *p, double cA, double cD, double scale, const double *y, double *d) {
    if (p->n == 6)
        rhs6(p, cA, cD, scale, y, d);
    else
        rhs_any(p, cA, cD, scale, y, d);
}

/* per entry: atol of its block + rtol times the larger magnitude of u and v over its row, at least
 * row_floor times the block's largest (dop853.py, scale_of with rows) */
INLINE void scales(int n, const double *u, const double *v, const double atol[2], double rtol,
                   double row_floor, double *rowmax, double *sc) {
    for (int q = 0; q < 2; q++) {
        double block = 0.0;
        for (int i = 0; i < n; i++) {
            double m = 0.0;
            for (int j = 0; j < n; j++) {
                double a = fabs(u[q * n * n + i * n + j]), b = fabs(v[q * n * n + i * n + j]);
                double x = a > b ? a : b;
                if (x > m || isnan(x)) m = x;
            }
            rowmax[q * n + i] = m;
            if (m > block || isnan(m)) block = m;
        }
        for (int i = 0; i < n; i++) {
            double m = rowmax[q * n + i];
            if (row_floor > 0.0 && row_floor * block > m) m = row_floor * block;
            sc[q * n + i] = atol[q] + rtol * m;
        }
    }
}

/* Hairer's initial step from |y| / |y'| over a segment of width 1 */
INLINE double first_step(int n, const double *y, const double *f, const double atol[2], double rtol,
                         double row_floor, double *rowmax, double *sc) {
    scales(n, y, y, atol, rtol, row_floor, rowmax, sc);
    double d0 = 0.0, d1 = 0.0;
    for (int q = 0; q < 2; q++)
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                int e = q * n * n + i * n + j;
                double a = fabs(y[e] / sc[q * n + i]), b = fabs(f[e] / sc[q * n + i]);
                if (a > d0) d0 = a;
                if (b > d1) d1 = b;
            }
    if (d0 < 1e-5 || d1 < 1e-5) return 1e-3;
    double h = 0.01 * d0 / d1;
    return h < 1.0 ? h : 1.0;
}

typedef struct {
    double end, length, lo, hi;
} Segment;

INLINE double alpha_in(const Problem *p, const Segment *g, int j, double sigma) {
    double s = g->end - (sigma - j) * g->length;
    if (s < g->lo) s = g->lo;
    if (s > g->hi) s = g->hi;
    return alpha_at(p, s);
}

INLINE void member_rhs(const Problem *p, const Segment *g, int j, double sigma, const double *y, double *d) {
    double a = alpha_in(p, g, j, sigma);
    rhs(p, 1.0 - a, a, g->length, y, d);
}

/* one member from sigma = 0 to m; y: its (2, n, n) terminal values in, solution out */
INLINE int member_body(const Problem *p, int m, const Segment *seg, const double *h_max, const double atol[2],
                       double rtol, double row_floor, long max_steps, double *y, double *work, long *evals) {
    const int n = p->n, dim = 2 * n * n;
    double *K = work, *ynew = K + STAGES * dim, *ys = ynew + dim, *S8 = ys + dim, *S5 = S8 + dim,
           *S3 = S5 + dim, *rowmax = S3 + dim, *sc = rowmax + 2 * n, *f = K;
    long steps = 0;
    for (int j = 0; j < m; j++) {
        const Segment *g = seg + j;
        if (g->length == 0.0) continue; /* padding: nothing changes over it */
        double t = j, end = j + 1.0;
        member_rhs(p, g, j, t, y, f);
        (*evals)++;
        double h = first_step(n, y, f, atol, rtol, row_floor, rowmax, sc);
        for (;;) {
            if (++steps > max_steps) return TK_TOO_MANY_STEPS;
            if (h > end - t) h = end - t;
            if (h > h_max[j]) h = h_max[j];
            /* K[0] = f already */
            for (int i = 1; i < STAGES; i++) { /* ys = y + h sum_l a_il K_l, the sum over whole stages */
                for (int e = 0; e < dim; e++) ys[e] = A_[i][0] * K[e];
                for (int l = 1; l < i; l++) {
                    const double a = A_[i][l], *Kl = K + l * dim;
                    if (a != 0.0)
                        for (int e = 0; e < dim; e++) ys[e] += a * Kl[e];
                }
                for (int e = 0; e < dim; e++) ys[e] = y[e] + h * ys[e];
                member_rhs(p, g, j, t + C_[i] * h, ys, K + i * dim);
            }
            *evals += STAGES - 1;
            double err = 0.0;
            int finite = 1;
            for (int e = 0; e < dim; e++) { /* the solution and both error estimates, stage by stage */
                S8[e] = B_[0] * K[e];
                S5[e] = E5_[0] * K[e];
                S3[e] = E3_[0] * K[e];
            }
            for (int l = 1; l < STAGES; l++) {
                const double b = B_[l], e5 = E5_[l], e3 = E3_[l], *Kl = K + l * dim;
                if (b == 0.0 && e5 == 0.0 && e3 == 0.0) continue;
                for (int e = 0; e < dim; e++) {
                    S8[e] += b * Kl[e];
                    S5[e] += e5 * Kl[e];
                    S3[e] += e3 * Kl[e];
                }
            }
            for (int e = 0; e < dim; e++) {
                ynew[e] = y[e] + h * S8[e];
                if (!isfinite(ynew[e])) finite = 0;
            }
            if (!finite) return TK_DIVERGED;
            scales(n, y, ynew, atol, rtol, row_floor, rowmax, sc);
            for (int e = 0; e < dim; e++) {
                double x = sc[e / n];
                double e5 = S5[e] / x, e3 = S3[e] / x;
                e5 *= e5;
                double den = sqrt(e5 + 0.01 * e3 * e3);
                double r = den > 0.0 ? e5 / den : 0.0;
                if (r > err) err = r;
            }
            err *= h;
            if (!isfinite(err)) return TK_DIVERGED;
            int accepted = err <= 1.0;
            double factor = err > 0.0 ? 0.9 * pow(err, -1.0 / 8.0) : INFINITY;
            double h_next = accepted ? (factor < 10.0 ? factor : 10.0) * h : (factor > 0.2 ? factor : 0.2) * h;
            if (!accepted && h_next < 1e-14 * m) return TK_STEP_TOO_SMALL;
            if (accepted) {
                t += h;
                memcpy(y, ynew, sizeof(double) * dim);
                double big = fabs(t) > end ? fabs(t) : end;
                if (end - t <= 0.0 || fabs(end - t) <= 4.0 * (nextafter(big, INFINITY) - big)) break;
                member_rhs(p, g, j, t, y, f);
                (*evals)++;
            }
            h = h_next;
        }
    }
    return TK_OK;
}

#define MEMBER_ARGS const Problem *p, int m, const Segment *seg, const double *h_max, const double atol[2], \
    double rtol, double row_floor, long max_steps, double *y, double *work, long *evals
static int member_base(MEMBER_ARGS) {
    return member_body(p, m, seg, h_max, atol, rtol, row_floor, max_steps, y, work, evals);
}

__attribute__((target("avx2,fma"))) static int member_avx2(MEMBER_ARGS) {
    return member_body(p, m, seg, h_max, atol, rtol, row_floor, max_steps, y, work, evals);
}

/* whether this processor runs member_avx2: AVX, FMA and AVX2 by CPUID, and the AVX registers
 * saved by the system (XGETBV); read here, not by __builtin_cpu_supports, which some compilers'
 * runtimes leave unset in a shared library */
EXPORT int tk_has_avx2(void) {
    unsigned a, b, c, d;
    if (!__get_cpuid(1, &a, &b, &c, &d)) return 0;
    if (!((c >> 12) & 1) || !((c >> 27) & 1) || !((c >> 28) & 1)) return 0; /* FMA, OSXSAVE, AVX */
    unsigned lo, hi;
    __asm__ volatile("xgetbv" : "=a"(lo), "=d"(hi) : "c"(0));
    if ((lo & 6) != 6) return 0; /* the XMM and YMM state */
    if (!__get_cpuid_count(7, 0, &a, &b, &c, &d)) return 0;
    return (b >> 5) & 1; /* AVX2 */
}

/* One call's members, shared by its threads: each takes the next member not yet taken. */
typedef struct {
    Problem p;
    int M, m;
    const double *seg, *h_max, *atol;
    double rtol, row_floor;
    long max_steps;
    double *P;
    long *evals;
    int *status; /* (M) each member's */
    int avx2;    /* member_avx2, else member_base */
    int next;    /* the next member to take (atomic) */
} Job;

static void *worker(void *arg) {
    Job *job = arg;
    const int n = job->p.n, nn = n * n, dim = 2 * nn, M = job->M, m = job->m;
    /* work (K: STAGES stages, ynew, ys, S8, S5, S3: (STAGES + 5) dim; rowmax, sc: 4 n), y (dim), h_max (m) */
    double *mem = malloc(sizeof(double) * ((size_t)(STAGES + 6) * dim + 4 * (size_t)n + (size_t)m));
    Segment *segs = malloc(sizeof(Segment) * (size_t)(m > 0 ? m : 1));
    double *work = mem, *y = mem ? work + (STAGES + 5) * dim + 4 * n : NULL, *hm = mem ? y + dim : NULL;
    for (;;) {
        int k = __atomic_fetch_add(&job->next, 1, __ATOMIC_RELAXED);
        if (k >= M) break;
        job->evals[k] = 0;
        if (!mem || !segs) {
            job->status[k] = TK_NO_MEMORY;
            continue;
        }
        for (int j = 0; j < m; j++) {
            segs[j].end = job->seg[(0 * m + j) * M + k];
            segs[j].length = job->seg[(1 * m + j) * M + k];
            segs[j].lo = job->seg[(2 * m + j) * M + k];
            segs[j].hi = job->seg[(3 * m + j) * M + k];
            hm[j] = job->h_max[j * M + k];
        }
        for (int q = 0; q < 2; q++) memcpy(y + q * nn, job->P + ((size_t)q * M + k) * nn, sizeof(double) * nn);
        double at[2] = {job->atol[k], job->atol[M + k]};
        job->status[k] = (job->avx2 ? member_avx2 : member_base)(&job->p, m, segs, hm, at, job->rtol, job->row_floor,
                                                                 job->max_steps, y, work, job->evals + k);
        for (int q = 0; q < 2; q++) memcpy(job->P + ((size_t)q * M + k) * nn, y + q * nn, sizeof(double) * nn);
    }
    free(mem);
    free(segs);
    return NULL;
}

/* All members, on up to `threads` threads (the calling one among them); each member is
 * integrated alone, so the numbers do not depend on the threads. Returns TK_OK, or the failure
 * of the first member that failed.
 * seg: (4, m, M) ends, lengths, lows, highs; h_max: (m, M); atol: (2, M);
 * P: (2, M, n, n), terminal values in, solutions out; evals (M): each member's evaluations of the
 * right-hand side; avx2: 1 for the AVX2/FMA build where the processor has them (its sums are
 * rounded otherwise: the numbers differ in the last bits), 0 for the one for any x86-64. */
EXPORT int tk_scheduled(int n, int M, int m, const double *A, const double *F, const double *Q,
                        const double *seg, const double *h_max, const double *atol, double rtol, double row_floor,
                        long max_steps, int pieces, long n_coeffs, const double *knots, const long *offsets,
                        const double *coeffs, double *P, long *evals, int threads, int avx2) {
    /* the table as alpha_at reads it: increasing knots, each piece's coefficients, all of them */
    if (pieces < 1 || offsets[0] != 0 || offsets[pieces] != n_coeffs) return TK_BAD_TABLE;
    for (int i = 0; i < pieces; i++)
        if (!(knots[i] < knots[i + 1]) || offsets[i] >= offsets[i + 1]) return TK_BAD_TABLE;
    int *status = malloc(sizeof(int) * (size_t)(M > 0 ? M : 1));
    if (!status) return TK_NO_MEMORY;
    Job job = {{n, A, F, Q, pieces, knots, offsets, coeffs}, M, m, seg, h_max, atol, rtol, row_floor,
               max_steps, P, evals, status, avx2 && tk_has_avx2(), 0};
    if (threads > M) threads = M;
    if (threads > TK_MAX_THREADS) threads = TK_MAX_THREADS;
    pthread_t others[TK_MAX_THREADS];
    int started = 0;
    for (int i = 1; i < threads; i++) { /* a thread that cannot start leaves its members to the others */
        if (pthread_create(&others[started], NULL, worker, &job) != 0) break;
        started++;
    }
    worker(&job);
    for (int i = 0; i < started; i++) pthread_join(others[i], NULL);
    int result = TK_OK;
    for (int k = 0; k < M; k++)
        if (status[k] != TK_OK) {
            result = status[k];
            break;
        }
    free(status);
    return result;
}
