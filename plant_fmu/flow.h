/* Exact flow of x' = M x + G v (v held) and event location: the C twin of plant_fmu/flow.py.
 *
 * C99 + libm. Used by the plant's and the compensator's C models. No allocation: all
 * objects are fixed-size structs the caller owns. See flow.py for the mathematics; the
 * functions here follow it step by step so that the numbers agree.
 */
#ifndef QLQG_FLOW_H
#define QLQG_FLOW_H

#define FLOW_MAXN 9   /* largest augmented matrix (states + inputs): 7 + 2 (the integral compensator) */
#define FLOW_MAXS 7   /* most states of a flow and of a signal map */
#define FLOW_MAXNM 20 /* largest n * m of an input matrix with n + m <= FLOW_MAXN */
#define FLOW_MAXT 16  /* terms of a modal signal (and of its derivatives): <= 2 FLOW_MAXS */
#define FLOW_MAX_ROOT_NODES 5000

/* expm(A) of an n x n row-major A into E (Higham 2005, Pade 13, as flow.expm).
 * Returns 0, or -1 if A is not finite or the Pade denominator is singular. */
int flow_expm(int n, const double *A, double *E);

/* Power-of-two balancing of A (flow._balance); d receives n scale factors. */
void flow_balance(int n, const double *A, double *d);

/* x' = M x + G v: n states, m inputs, the augmented matrix and its balancing. */
typedef struct {
    int n, m;
    double M[FLOW_MAXS * FLOW_MAXS];
    double G[FLOW_MAXNM];
    double aug[FLOW_MAXN * FLOW_MAXN];
    double d[FLOW_MAXN];
} flow_affine;

/* M: n x n, G: n x m (row-major), 1 <= n <= FLOW_MAXS, n + m <= FLOW_MAXN. Returns 0, or -1
 * for bad sizes / non-finite data. */
int flow_affine_init(flow_affine *f, int n, int m, const double *M, const double *G);
/* Phi(t) (n x n) and Gamma(t) (n x m), row-major (AffineFlow.transition). 0 or -1. */
int flow_transition(const flow_affine *f, double t, double *Phi, double *Gam);

/* g(t) = p0 + sum Re(c_k e^{lam_k t}) + sum q_j phi1(lam_j, t) (flow.ModalSignal). */
typedef struct {
    double lr, li;   /* lambda (li = 0 and cplx = 0 for a real mode) */
    double cr, ci;   /* coefficient */
    int cplx;
} flow_term;

typedef struct {
    double p0;
    int nex, nph;
    flow_term ex[FLOW_MAXT];
    double ph_l[FLOW_MAXT], ph_q[FLOW_MAXT];
} flow_signal;

/* A signal with its first five derivatives (first_root and the Taylor bounds need them). */
typedef struct {
    flow_signal d[6];
    int nodes;       /* intervals examined by the last first_root */
} flow_chain;

/* Modal form of g(t) = a . x(t) + d of a flow (flow.SignalMap). */
typedef struct {
    int n, m, nreal, ncplx;
    double real_lam[FLOW_MAXS];
    double real_cx[FLOW_MAXS][FLOW_MAXN];
    double real_q[FLOW_MAXS][FLOW_MAXN];
    double cplx_lr[FLOW_MAXS], cplx_li[FLOW_MAXS];
    double cplx_cr[FLOW_MAXS][FLOW_MAXN], cplx_ci[FLOW_MAXS][FLOW_MAXN];
    double p_row[FLOW_MAXN];
} flow_map;

/* Build the map; returns 0, or -1 if the modal form is unavailable (ModalError:
 * eigenvector condition > 1e6, the eigenvalue iteration did not converge, or n outside
 * 1..FLOW_MAXS). */
int flow_map_init(flow_map *s, const flow_affine *f, const double *a);
/* The signal of x0 (n), v (m), offset d (SignalMap.signal). */
void flow_map_signal(const flow_map *s, const double *x0, const double *v, double d,
                     flow_signal *g);
/* SignalMap.quick_bounds over [0, t]. */
void flow_map_quick_bounds(const flow_map *s, const double *x0, const double *v, double d,
                           double t, double *lo, double *hi);

double flow_phi1(double lam, double t);
double flow_value(const flow_signal *g, double t);
void flow_scaled(const flow_signal *g, double k, double offset, flow_signal *out);
void flow_derivative(const flow_signal *g, flow_signal *out);
void flow_bounds(const flow_signal *g, double a, double b, double *lo, double *hi);

/* ModalSignal.first_root of chain->d[0]: 0 and *found = 0/1 with *root, or -1
 * (RootSearchError: overflow, or more than max_nodes intervals); start_order 0 = None. */
int flow_first_root(flow_chain *c, double t_end, int start_order, int max_nodes,
                    int *found, double *root);
/* Spectral radius and largest |imaginary part| of the eigenvalues of a real n x n
 * matrix, n <= FLOW_MAXS (numpy.linalg.eigvals); returns rho. Should the eigenvalue
 * iteration of n >= 5 not converge, both are bounded by the matrix's infinity norm
 * (a finer sample grid, never a coarser one). */
double flow_spectral(int n, const double *M, double *rho, double *omega);

/* Fill c->d[1..5] from c->d[0]. */
void flow_chain_build(flow_chain *c);

#endif
