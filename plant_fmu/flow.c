/* Exact flow of x' = M x + G v and event location: the C twin of plant_fmu/flow.py.
 *
 * Each function names the flow.py function it ports; the algorithms are the same
 * (Pade 13 scaling and squaring on the balanced augmented matrix, modal signals,
 * branch-and-bound first root with modal and Taylor bounds, safeguarded Newton).
 * The eigenvalues of the modal systems (numpy's LAPACK call in Python) are the roots of
 * the characteristic polynomial for n <= 4 (the plant's 2 x 2 and 3 x 3 maps, the 4-state
 * compensator), and for n >= 5 (the integral compensator's 7 states) come from the
 * Hessenberg QR algorithm: the polynomial's Faddeev-LeVerrier coefficients lose the small
 * eigenvalues of a 7 x 7 segment to 3e-11 absolute (its integrator and prefilter pole;
 * measured against numpy on the integral design), the QR iteration is backward stable.
 * Eigenvectors are null vectors of M - lam I; the modal coefficients do not depend on how
 * the eigenvectors are scaled, so C and Python agree to rounding.
 */
#include "flow.h"

#include <complex.h>
#include <float.h>
#include <math.h>
#include <string.h>

/* |z| as glibc's cabs computes it (hypot of the parts), without a call into the C library's
 * complex functions: the Windows UCRT that wine provides lacks cabs and cexp. */
static double c_abs(double complex z) { return hypot(creal(z), cimag(z)); }

#define EPS DBL_EPSILON
#define TWO_PI (2.0 * 3.14159265358979323846)
#define PI 3.14159265358979323846

static const double B13[14] = {
    64764752532480000.0, 32382376266240000.0, 7771770303897600.0,
    1187353796428800.0, 129060195264000.0, 10559470521600.0, 670442572800.0,
    33522128640.0, 1323241920.0, 40840800.0, 960960.0, 16380.0, 182.0, 1.0};
static const double THETA13 = 5.371920351148152e0;

static void matmul(int n, const double *A, const double *B, double *C)
{
    double T[FLOW_MAXN * FLOW_MAXN];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double s = 0.0;
            for (int k = 0; k < n; k++) s += A[i * n + k] * B[k * n + j];
            T[i * n + j] = s;
        }
    memcpy(C, T, sizeof(double) * n * n);
}

/* Solve A X = B (n x n each) by LU with partial pivoting (np.linalg.solve). */
static int solve(int n, double *A, double *B)
{
    for (int k = 0; k < n; k++) {
        int p = k;
        for (int i = k + 1; i < n; i++)
            if (fabs(A[i * n + k]) > fabs(A[p * n + k])) p = i;
        if (A[p * n + k] == 0.0) return -1;
        if (p != k)
            for (int j = 0; j < n; j++) {
                double t = A[k * n + j]; A[k * n + j] = A[p * n + j]; A[p * n + j] = t;
                t = B[k * n + j]; B[k * n + j] = B[p * n + j]; B[p * n + j] = t;
            }
        for (int i = k + 1; i < n; i++) {
            double l = A[i * n + k] / A[k * n + k];
            for (int j = k; j < n; j++) A[i * n + j] -= l * A[k * n + j];
            for (int j = 0; j < n; j++) B[i * n + j] -= l * B[k * n + j];
        }
    }
    for (int j = 0; j < n; j++)
        for (int i = n - 1; i >= 0; i--) {
            double s = B[i * n + j];
            for (int k = i + 1; k < n; k++) s -= A[i * n + k] * B[k * n + j];
            B[i * n + j] = s / A[i * n + i];
        }
    return 0;
}

/* flow.expm / flow._pade13 */
int flow_expm(int n, const double *A0, double *E)
{
    double A[FLOW_MAXN * FLOW_MAXN] = {0}, A2[FLOW_MAXN * FLOW_MAXN], A4[FLOW_MAXN * FLOW_MAXN];
    double A6[FLOW_MAXN * FLOW_MAXN], U[FLOW_MAXN * FLOW_MAXN], V[FLOW_MAXN * FLOW_MAXN];
    double T[FLOW_MAXN * FLOW_MAXN] = {0}, P[FLOW_MAXN * FLOW_MAXN], Q[FLOW_MAXN * FLOW_MAXN];
    int nn = n * n;
    double norm = 0.0;
    for (int i = 0; i < nn; i++)
        if (!isfinite(A0[i])) return -1;
    for (int j = 0; j < n; j++) {
        double c = 0.0;
        for (int i = 0; i < n; i++) c += fabs(A0[i * n + j]);
        if (c > norm) norm = c;
    }
    int s = 0;
    if (norm > 0.0) {
        double e = ceil(log2(norm / THETA13));
        s = e > 0.0 ? (int)e : 0;
    }
    double scale = ldexp(1.0, s);   /* 2**s, exact */
    for (int i = 0; i < nn; i++) A[i] = A0[i] / scale;
    const double *b = B13;
    matmul(n, A, A, A2);
    matmul(n, A2, A2, A4);
    matmul(n, A4, A2, A6);
    for (int i = 0; i < nn; i++) T[i] = b[13] * A6[i] + b[11] * A4[i] + b[9] * A2[i];
    matmul(n, A6, T, U);
    for (int i = 0; i < nn; i++) U[i] += b[7] * A6[i] + b[5] * A4[i] + b[3] * A2[i];
    for (int i = 0; i < n; i++) U[i * n + i] += b[1];
    matmul(n, A, U, U);
    for (int i = 0; i < nn; i++) T[i] = b[12] * A6[i] + b[10] * A4[i] + b[8] * A2[i];
    matmul(n, A6, T, V);
    for (int i = 0; i < nn; i++) V[i] += b[6] * A6[i] + b[4] * A4[i] + b[2] * A2[i];
    for (int i = 0; i < n; i++) V[i * n + i] += b[0];
    for (int i = 0; i < nn; i++) { Q[i] = V[i] - U[i]; P[i] = V[i] + U[i]; }
    if (solve(n, Q, P)) return -1;
    for (int k = 0; k < s; k++) matmul(n, P, P, P);
    memcpy(E, P, sizeof(double) * nn);
    return 0;
}

/* flow._balance (rows or columns whose norm overflows are left unscaled) */
void flow_balance(int n, const double *A, double *d)
{
    double B[FLOW_MAXN * FLOW_MAXN];
    for (int i = 0; i < n; i++) {
        d[i] = 1.0;
        for (int j = 0; j < n; j++) B[i * n + j] = i == j ? 0.0 : fabs(A[i * n + j]);
    }
    for (int it = 0; it < 20; it++) {
        int changed = 0;
        for (int i = 0; i < n; i++) {
            double c = 0.0, r = 0.0;
            for (int k = 0; k < n; k++) { c += B[k * n + i]; r += B[i * n + k]; }
            if (c == 0.0 || r == 0.0) continue;
            if (!isfinite(c + r)) continue;   /* an overflowing norm: halving inf never ends */
            double f = 1.0;
            while (c < r / 2.0) { c *= 2.0; r /= 2.0; f *= 2.0; }
            while (c >= r * 2.0) { c /= 2.0; r *= 2.0; f /= 2.0; }
            if (f != 1.0) {
                d[i] *= f;
                for (int k = 0; k < n; k++) { B[k * n + i] *= f; B[i * n + k] /= f; }
                changed = 1;
            }
        }
        if (!changed) break;
    }
}

int flow_affine_init(flow_affine *f, int n, int m, const double *M, const double *G)
{
    if (n < 1 || n > FLOW_MAXS || m < 0 || n + m > FLOW_MAXN || n * m > FLOW_MAXNM) return -1;
    memset(f, 0, sizeof *f);
    f->n = n;
    f->m = m;
    int N = n + m;
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) {
            if (!isfinite(M[i * n + j])) return -1;
            f->M[i * n + j] = M[i * n + j];
            f->aug[i * N + j] = M[i * n + j];
        }
        for (int j = 0; j < m; j++) {
            if (!isfinite(G[i * m + j])) return -1;
            f->G[i * m + j] = G[i * m + j];
            f->aug[i * N + n + j] = G[i * m + j];
        }
    }
    flow_balance(N, f->aug, f->d);
    return 0;
}

/* AffineFlow.transition; on failure Phi and Gam are NaN (never left unset) */
int flow_transition(const flow_affine *f, double t, double *Phi, double *Gam)
{
    int n = f->n, m = f->m, N = n + m;
    double Ab[FLOW_MAXN * FLOW_MAXN] = {0}, E[FLOW_MAXN * FLOW_MAXN];
    for (int i = 0; i < n * n; i++) Phi[i] = NAN;
    for (int i = 0; i < n * m; i++) Gam[i] = NAN;
    if (!isfinite(t)) return -1;
    const double *d = f->d;
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) Ab[i * N + j] = f->aug[i * N + j] * (d[j] / d[i]) * t;
    if (flow_expm(N, Ab, E)) return -1;
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++) E[i * N + j] *= d[i] / d[j];
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < n; j++) Phi[i * n + j] = E[i * N + j];
        for (int j = 0; j < m; j++) Gam[i * m + j] = E[i * N + n + j];
    }
    return 0;
}

/* ------------------------------------------------------------------ modal form */

/* Eigenvalues of a real n x n (n <= 4) matrix: roots of its characteristic polynomial
 * (Faddeev-LeVerrier coefficients, Durand-Kerner iteration, Newton polish). */
static void eigvals_poly(int n, const double *M, double complex *lam)
{
    double c[FLOW_MAXS + 1] = {1.0};   /* lambda^n + c1 lambda^(n-1) + ... + cn */
    double Mk[FLOW_MAXS * FLOW_MAXS], T[FLOW_MAXS * FLOW_MAXS];
    memcpy(Mk, M, sizeof(double) * n * n);
    for (int k = 1; k <= n; k++) {
        double tr = 0.0;
        for (int i = 0; i < n; i++) tr += Mk[i * n + i];
        c[k] = -tr / k;
        /* Mk <- M (Mk + c_k I) */
        for (int i = 0; i < n; i++) Mk[i * n + i] += c[k];
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) {
                double s = 0.0;
                for (int l = 0; l < n; l++) s += M[i * n + l] * Mk[l * n + j];
                T[i * n + j] = s;
            }
        memcpy(Mk, T, sizeof(double) * n * n);
    }
    double R = 0.0;                     /* root radius bound */
    for (int k = 1; k <= n; k++) {
        double r = pow(fabs(c[k]), 1.0 / k);
        if (r > R) R = r;
    }
    if (R == 0.0) { for (int i = 0; i < n; i++) lam[i] = 0.0; return; }
    for (int i = 0; i < n; i++) {      /* R e^{i phi}, without cexp (wine's ucrtbase lacks it) */
        double phi = 0.4 + TWO_PI * i / n;
        lam[i] = R * cos(phi) + I * (R * sin(phi));
    }
    for (int it = 0; it < 500; it++) {
        double change = 0.0;
        for (int i = 0; i < n; i++) {
            double complex p = 1.0, den = 1.0;
            for (int k = 1; k <= n; k++) p = p * lam[i] + c[k];
            for (int j = 0; j < n; j++)
                if (j != i) den *= lam[i] - lam[j];
            if (den == 0.0) den = EPS * R;
            double complex dl = p / den;
            lam[i] -= dl;
            double a = c_abs(dl) / (c_abs(lam[i]) + EPS * R);
            if (a > change) change = a;
        }
        if (change < 1e-15) break;
    }
    for (int i = 0; i < n; i++) {       /* Newton polish on the polynomial */
        for (int it = 0; it < 3; it++) {
            double complex p = 1.0, dp = 0.0;
            for (int k = 1; k <= n; k++) { dp = dp * lam[i] + p; p = p * lam[i] + c[k]; }
            if (dp != 0.0) lam[i] -= p / dp;
        }
        if (fabs(cimag(lam[i])) <= 1e-12 * c_abs(lam[i])) lam[i] = creal(lam[i]);
    }
}

/* Householder reduction of a (row-major n x n) to upper Hessenberg form, in place
 * (EISPACK orthes); the entries below the subdiagonal are set to 0. */
static void hessenberg(int n, double *a)
{
    double ort[FLOW_MAXS];
    for (int m = 1; m < n - 1; m++) {
        double scale = 0.0;
        for (int i = m; i < n; i++) scale += fabs(a[i * n + m - 1]);
        if (scale == 0.0) continue;
        double h = 0.0;
        for (int i = n - 1; i >= m; i--) {
            ort[i] = a[i * n + m - 1] / scale;
            h += ort[i] * ort[i];
        }
        double g = sqrt(h);
        if (ort[m] > 0.0) g = -g;
        h -= ort[m] * g;
        ort[m] -= g;
        for (int j = m; j < n; j++) {           /* (I - u u'/h) A */
            double f = 0.0;
            for (int i = n - 1; i >= m; i--) f += ort[i] * a[i * n + j];
            f /= h;
            for (int i = m; i < n; i++) a[i * n + j] -= f * ort[i];
        }
        for (int i = 0; i < n; i++) {           /* A (I - u u'/h) */
            double f = 0.0;
            for (int j = n - 1; j >= m; j--) f += ort[j] * a[i * n + j];
            f /= h;
            for (int j = m; j < n; j++) a[i * n + j] -= f * ort[j];
        }
        a[m * n + m - 1] = scale * g;
        for (int i = m + 1; i < n; i++) a[i * n + m - 1] = 0.0;
    }
}

#define A(i, j) a[((i) - 1) * n + (j) - 1]      /* 1-based, as EISPACK writes it */

/* The norm hqr splits against: the sum of |a_ij| over the Hessenberg part. */
static double hqr_norm(int n, const double *a)
{
    double anorm = 0.0;
    for (int i = 1; i <= n; i++)
        for (int j = i > 1 ? i - 1 : 1; j <= n; j++) anorm += fabs(A(i, j));
    return anorm;
}

/* The top l of the active block l..nn: the lowest subdiagonal element that is negligible
 * against its diagonal neighbours is set to 0 and splits the matrix there (l = 1: none is). */
static int hqr_split(int n, double *a, int nn, double anorm)
{
    int l;
    for (l = nn; l >= 2; l--) {
        double s = fabs(A(l - 1, l - 1)) + fabs(A(l, l));
        if (s == 0.0) s = anorm;
        if (fabs(A(l, l - 1)) <= EPS * s) {
            A(l, l - 1) = 0.0;
            break;
        }
    }
    return l;
}

/* The two roots of the trailing 2x2 block (diagonal y, x; w the product of its off-diagonal
 * elements), shifted back by t, into wr[nn-1..nn] and wi[nn-1..nn]. */
static void hqr_pair(double x, double y, double w, double t, int nn, double *wr, double *wi)
{
    double p = 0.5 * (y - x);
    double q = p * p + w;
    double z = sqrt(fabs(q));
    x += t;
    if (q >= 0.0) {
        z = p + (p >= 0.0 ? fabs(z) : -fabs(z));
        wr[nn - 1] = wr[nn] = x + z;
        if (z != 0.0) wr[nn] = x - w / z;
        wi[nn - 1] = wi[nn] = 0.0;
    } else {
        wr[nn - 1] = wr[nn] = x + p;
        wi[nn] = z;
        wi[nn - 1] = -z;
    }
}

/* EISPACK's exceptional shift (iterations 10, 20, 40 without a split): the diagonal moves by x,
 * accumulated in *t, and x, y, w become the ad hoc shift's data. */
static void hqr_exceptional_shift(int n, double *a, int nn, double *t, double *x, double *y, double *w)
{
    *t += *x;
    for (int i = 1; i <= nn; i++) A(i, i) -= *x;
    double s = fabs(A(nn, nn - 1)) + fabs(A(nn - 1, nn - 2));
    *y = *x = 0.75 * s;
    *w = -0.4375 * s * s;
}

/* Where the double-shift QR step starts: the m in l..nn-2 at two consecutive small subdiagonal
 * elements (m = l if there are none), and pqr, the first column of the shifted product there (scaled). */
static int hqr_start(int n, const double *a, int nn, int l, double x, double y, double w, double *pqr)
{
    double p = 0.0, q = 0.0, r = 0.0;
    int m;
    for (m = nn - 2; m >= l; m--) {
        double z = A(m, m);
        r = x - z;
        double s = y - z;
        p = (r * s - w) / A(m + 1, m) + A(m, m + 1);
        q = A(m + 1, m + 1) - z - r - s;
        r = A(m + 2, m + 1);
        s = fabs(p) + fabs(q) + fabs(r);
        p /= s;
        q /= s;
        r /= s;
        if (m == l) break;
        double u = fabs(A(m, m - 1)) * (fabs(q) + fabs(r));
        double v = fabs(p) * (fabs(A(m - 1, m - 1)) + fabs(z) + fabs(A(m + 1, m + 1)));
        if (u <= EPS * v) break;
    }
    pqr[0] = p;
    pqr[1] = q;
    pqr[2] = r;
    return m;
}

/* One Francis double-shift QR step on rows l..nn from column m, started with the first column
 * p, q, r of hqr_start: a Householder reflection of order 3 (2 at the end) per column. */
static void hqr_qr_step(int n, double *a, int nn, int l, int m, double p, double q, double r)
{
    double s, x = 0.0, y, z;
    for (int i = m + 2; i <= nn; i++) {
        A(i, i - 2) = 0.0;
        if (i != m + 2) A(i, i - 3) = 0.0;
    }
    for (int k = m; k <= nn - 1; k++) {
        if (k != m) {
            p = A(k, k - 1);
            q = A(k + 1, k - 1);
            r = 0.0;
            if (k != nn - 1) r = A(k + 2, k - 1);
            if ((x = fabs(p) + fabs(q) + fabs(r)) != 0.0) {
                p /= x;
                q /= x;
                r /= x;
            }
        }
        s = sqrt(p * p + q * q + r * r);
        if (p < 0.0) s = -s;
        if (s != 0.0) {
            if (k == m) {
                if (l != m) A(k, k - 1) = -A(k, k - 1);
            } else {
                A(k, k - 1) = -s * x;
            }
            p += s;
            x = p / s;
            y = q / s;
            z = r / s;
            q /= p;
            r /= p;
            for (int j = k; j <= nn; j++) {
                p = A(k, j) + q * A(k + 1, j);
                if (k != nn - 1) {
                    p += r * A(k + 2, j);
                    A(k + 2, j) -= p * z;
                }
                A(k + 1, j) -= p * y;
                A(k, j) -= p * x;
            }
            int mmin = nn < k + 3 ? nn : k + 3;
            for (int i = l; i <= mmin; i++) {
                p = x * A(i, k) + y * A(i, k + 1);
                if (k != nn - 1) {
                    p += z * A(i, k + 2);
                    A(i, k + 2) -= p * r;
                }
                A(i, k + 1) -= p * q;
                A(i, k) -= p;
            }
        }
    }
}

/* Eigenvalues of an upper Hessenberg matrix by the shifted (Francis double-shift) QR
 * algorithm (EISPACK hqr; a is overwritten). Real eigenvalues have an imaginary part of
 * exactly 0, complex ones come in conjugate pairs. 0, or -1 without convergence. */
static int hqr(int n, double *a, double complex *lam)
{
    double wr[FLOW_MAXS + 1], wi[FLOW_MAXS + 1];
    double t = 0.0, anorm = hqr_norm(n, a);
    int nn = n;
    while (nn >= 1) {
        int its = 0, l;
        do {
            l = hqr_split(n, a, nn, anorm);
            double x = A(nn, nn);
            if (l == nn) {                        /* one root found */
                wr[nn] = x + t;
                wi[nn--] = 0.0;
            } else {
                double y = A(nn - 1, nn - 1), w = A(nn, nn - 1) * A(nn - 1, nn);
                if (l == nn - 1) {                /* two roots found */
                    hqr_pair(x, y, w, t, nn, wr, wi);
                    nn -= 2;
                } else {
                    if (its == 60) return -1;
                    if (its == 10 || its == 20 || its == 40) hqr_exceptional_shift(n, a, nn, &t, &x, &y, &w);
                    ++its;
                    double pqr[3];
                    int m = hqr_start(n, a, nn, l, x, y, w, pqr);
                    hqr_qr_step(n, a, nn, l, m, pqr[0], pqr[1], pqr[2]);
                }
            }
        } while (l < nn - 1);
    }
    for (int i = 0; i < n; i++) lam[i] = wr[i + 1] + I * wi[i + 1];
    for (int i = 0; i < n; i++)
        if (!(isfinite(wr[i + 1]) && isfinite(wi[i + 1]))) return -1;
    return 0;
}
#undef A

/* Eigenvalues of a real n x n matrix, n <= FLOW_MAXS: 0, or -1 (no convergence). */
static int eigvals(int n, const double *M, double complex *lam)
{
    if (n <= 4) {
        eigvals_poly(n, M, lam);
        return 0;
    }
    double H[FLOW_MAXS * FLOW_MAXS];
    memcpy(H, M, sizeof(double) * n * n);
    hessenberg(n, H);
    return hqr(n, H, lam);
}

double flow_spectral(int n, const double *M, double *rho, double *omega)
{
    double complex lam[FLOW_MAXS];
    *rho = 0.0;
    *omega = 0.0;
    if (n >= 5) {                       /* balanced (exact similarity), then QR */
        double d[FLOW_MAXS], Mb[FLOW_MAXS * FLOW_MAXS];
        flow_balance(n, M, d);
        for (int i = 0; i < n; i++)
            for (int j = 0; j < n; j++) Mb[i * n + j] = M[i * n + j] * (d[j] / d[i]);
        if (eigvals(n, Mb, lam)) {      /* no convergence: |lambda| <= ||M||_inf */
            for (int i = 0; i < n; i++) {
                double s = 0.0;
                for (int j = 0; j < n; j++) s += fabs(M[i * n + j]);
                if (s > *rho) *rho = s;
            }
            *omega = *rho;
            return *rho;
        }
    } else {
        eigvals(n, M, lam);
    }
    for (int i = 0; i < n; i++) {
        if (c_abs(lam[i]) > *rho) *rho = c_abs(lam[i]);
        if (fabs(cimag(lam[i])) > *omega) *omega = fabs(cimag(lam[i]));
    }
    return *rho;
}

/* Null vector of (M - lam I), any n >= 2: Gaussian elimination with complete pivoting of
 * n - 1 pivots, the last unknown set to 1, back substitution. */
static void null_vector_pivoting(int n, const double *M, double complex lam, double complex *v)
{
    double complex A[FLOW_MAXS * FLOW_MAXS], x[FLOW_MAXS];
    int col[FLOW_MAXS];
    for (int j = 0; j < n; j++) col[j] = j;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) A[i * n + j] = M[i * n + j] - (i == j ? lam : 0.0);
    for (int k = 0; k < n - 1; k++) {
        int p = k, q = k;
        for (int i = k; i < n; i++)
            for (int j = k; j < n; j++)
                if (c_abs(A[i * n + j]) > c_abs(A[p * n + q])) { p = i; q = j; }
        for (int j = 0; j < n; j++) { double complex t = A[k * n + j]; A[k * n + j] = A[p * n + j]; A[p * n + j] = t; }
        for (int i = 0; i < n; i++) { double complex t = A[i * n + k]; A[i * n + k] = A[i * n + q]; A[i * n + q] = t; }
        int t = col[k]; col[k] = col[q]; col[q] = t;
        if (A[k * n + k] == 0.0) continue;
        for (int i = k + 1; i < n; i++) {
            double complex l = A[i * n + k] / A[k * n + k];
            for (int j = k; j < n; j++) A[i * n + j] -= l * A[k * n + j];
        }
    }
    x[n - 1] = 1.0;
    for (int k = n - 2; k >= 0; k--) {
        double complex s = 0.0;
        for (int j = k + 1; j < n; j++) s += A[k * n + j] * x[j];
        x[k] = A[k * n + k] != 0.0 ? -s / A[k * n + k] : 0.0;
    }
    for (int k = 0; k < n; k++) v[col[k]] = x[k];
}

/* The closed forms for n <= 3 (the plant's maps), complete pivoting from n = 4 on; v = 0
 * where no candidate is finite */
static void null_vector_closed(int n, const double *M, double complex lam, double complex *v)
{
    double complex A[9];
    for (int i = 0; i < n; i++) v[i] = 0.0;
    if (n >= 4) { null_vector_pivoting(n, M, lam, v); return; }
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) A[i * n + j] = M[i * n + j] - (i == j ? lam : 0.0);
    if (n == 1) { v[0] = 1.0; return; }
    if (n == 2) {
        double complex a[2] = {A[1], -A[0]}, b[2] = {-A[3], A[2]};
        double na = c_abs(a[0]) + c_abs(a[1]), nb = c_abs(b[0]) + c_abs(b[1]);
        const double complex *w = na >= nb ? a : b;
        if (na == 0.0 && nb == 0.0) { v[0] = 1.0; v[1] = 0.0; return; }
        v[0] = w[0]; v[1] = w[1];
        return;
    }
    double best = -1.0;
    for (int p = 0; p < 3; p++)
        for (int q = p + 1; q < 3; q++) {
            const double complex *r = A + 3 * p, *s = A + 3 * q;
            double complex w[3] = {r[1] * s[2] - r[2] * s[1], r[2] * s[0] - r[0] * s[2],
                                   r[0] * s[1] - r[1] * s[0]};
            double nw = c_abs(w[0]) + c_abs(w[1]) + c_abs(w[2]);
            if (nw > best) { best = nw; v[0] = w[0]; v[1] = w[1]; v[2] = w[2]; }
        }
}

/* Null vector of (M - lam I), n <= FLOW_MAXS: closed forms for n <= 3 (the plant's maps),
 * complete pivoting from n = 4 on. v is always set: 0 and -1 if no finite, non-zero
 * vector is found (a non-finite matrix or eigenvalue: all cross products NaN). */
static int null_vector(int n, const double *M, double complex lam, double complex *v)
{
    null_vector_closed(n, M, lam, v);
    double nv = 0.0;
    for (int i = 0; i < n; i++) nv += c_abs(v[i]);
    if (isfinite(nv) && nv > 0.0) return 0;
    for (int i = 0; i < n; i++) v[i] = 0.0;
    return -1;
}

/* Complex Gauss-Jordan inverse, n <= FLOW_MAXS; -1 if singular. */
static int cinv(int n, const double complex *A0, double complex *X)
{
    double complex A[FLOW_MAXS * FLOW_MAXS];
    memcpy(A, A0, sizeof(double complex) * n * n);
    for (int i = 0; i < n * n; i++) X[i] = 0.0;
    for (int i = 0; i < n; i++) X[i * n + i] = 1.0;
    for (int k = 0; k < n; k++) {
        int p = k;
        for (int i = k + 1; i < n; i++)
            if (c_abs(A[i * n + k]) > c_abs(A[p * n + k])) p = i;
        if (A[p * n + k] == 0.0) return -1;
        for (int j = 0; j < n; j++) {
            double complex t = A[k * n + j]; A[k * n + j] = A[p * n + j]; A[p * n + j] = t;
            t = X[k * n + j]; X[k * n + j] = X[p * n + j]; X[p * n + j] = t;
        }
        double complex piv = A[k * n + k];
        for (int j = 0; j < n; j++) { A[k * n + j] /= piv; X[k * n + j] /= piv; }
        for (int i = 0; i < n; i++)
            if (i != k) {
                double complex l = A[i * n + k];
                for (int j = 0; j < n; j++) { A[i * n + j] -= l * A[k * n + j]; X[i * n + j] -= l * X[k * n + j]; }
            }
    }
    return 0;
}

/* AffineFlow.modal + SignalMap.__init__ */
int flow_map_init(flow_map *s, const flow_affine *f, const double *a)
{
    int n = f->n, m = f->m;
    double complex lam[FLOW_MAXS], V[FLOW_MAXS * FLOW_MAXS], W[FLOW_MAXS * FLOW_MAXS];
    double complex Vb[FLOW_MAXS * FLOW_MAXS], Wb[FLOW_MAXS * FLOW_MAXS];
    if (n < 1 || n > FLOW_MAXS) return -1;
    memset(s, 0, sizeof *s);
    s->n = n;
    s->m = m;
    /* eigenvalues on the balanced M (as AffineFlow.modal) */
    double Mb[FLOW_MAXS * FLOW_MAXS];
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) Mb[i * n + j] = f->M[i * n + j] * (f->d[j] / f->d[i]);
    if (eigvals(n, Mb, lam)) return -1;
    for (int k = 0; k < n; k++) {
        double complex v[FLOW_MAXS];
        if (null_vector(n, Mb, lam[k], v)) return -1;
        double nv = 0.0;
        for (int i = 0; i < n; i++) nv += creal(v[i] * conj(v[i]));
        nv = sqrt(nv);
        if (!(nv > 0.0)) return -1;
        for (int i = 0; i < n; i++) Vb[i * n + k] = v[i] / nv;
    }
    if (cinv(n, Vb, Wb)) return -1;
    double fv = 0.0, fw = 0.0;           /* Frobenius condition number, >= the 2-norm one */
    for (int i = 0; i < n * n; i++) { fv += creal(Vb[i] * conj(Vb[i])); fw += creal(Wb[i] * conj(Wb[i])); }
    double cond = sqrt(fv) * sqrt(fw);
    if (!isfinite(cond) || cond > 1e6) return -1;
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            V[i * n + j] = Vb[i * n + j] * f->d[i];
            W[i * n + j] = Wb[i * n + j] / f->d[j];
        }
    for (int k = 0; k < n; k++) {
        double complex lk = lam[k], alpha = 0.0;
        for (int i = 0; i < n; i++) alpha += a[i] * V[i * n + k];
        if (cimag(lk) == 0.0) {
            int r = s->nreal++;
            s->real_lam[r] = creal(lk);
            for (int j = 0; j < n; j++) s->real_cx[r][j] = creal(W[k * n + j]) * creal(alpha);
            for (int j = 0; j < m; j++) {
                double q = 0.0;
                for (int i = 0; i < n; i++) q += creal(W[k * n + i]) * creal(alpha) * f->G[i * m + j];
                s->real_q[r][n + j] = q;
            }
        } else if (cimag(lk) > 0.0) {
            int r = s->ncplx++;
            s->cplx_lr[r] = creal(lk);
            s->cplx_li[r] = cimag(lk);
            for (int j = 0; j < n; j++) {
                double complex c = 2.0 * alpha * W[k * n + j];
                s->cplx_cr[r][j] = creal(c);
                s->cplx_ci[r][j] = cimag(c);
            }
            for (int j = 0; j < m; j++) {
                double complex wg = 0.0;
                for (int i = 0; i < n; i++) wg += W[k * n + i] * f->G[i * m + j];
                double complex cv = 2.0 * alpha * wg / lk;
                s->p_row[n + j] -= creal(cv);
                s->cplx_cr[r][n + j] = creal(cv);
                s->cplx_ci[r][n + j] = cimag(cv);
            }
        }
    }
    return 0;
}

void flow_map_signal(const flow_map *s, const double *x0, const double *v, double d, flow_signal *g)
{
    double z[FLOW_MAXN];
    int n = s->n, N = s->n + s->m;
    for (int i = 0; i < n; i++) z[i] = x0[i];
    for (int i = 0; i < s->m; i++) z[n + i] = v[i];
    double p0 = d;
    for (int i = 0; i < N; i++) p0 += s->p_row[i] * z[i];
    g->p0 = p0;
    g->nex = g->nph = 0;
    for (int k = 0; k < s->nreal; k++) {
        double c = 0.0, q = 0.0;
        for (int i = 0; i < N; i++) { c += s->real_cx[k][i] * z[i]; q += s->real_q[k][i] * z[i]; }
        if (c != 0.0) {
            flow_term *t = &g->ex[g->nex++];
            t->lr = s->real_lam[k]; t->li = 0.0; t->cr = c; t->ci = 0.0; t->cplx = 0;
        }
        if (q != 0.0) { g->ph_l[g->nph] = s->real_lam[k]; g->ph_q[g->nph++] = q; }
    }
    for (int k = 0; k < s->ncplx; k++) {
        double cr = 0.0, ci = 0.0;
        for (int i = 0; i < N; i++) { cr += s->cplx_cr[k][i] * z[i]; ci += s->cplx_ci[k][i] * z[i]; }
        if (cr != 0.0 || ci != 0.0) {
            flow_term *t = &g->ex[g->nex++];
            t->lr = s->cplx_lr[k]; t->li = s->cplx_li[k]; t->cr = cr; t->ci = ci; t->cplx = 1;
        }
    }
}

double flow_phi1(double lam, double t)
{
    double x = lam * t;
    if (x == 0.0) return t;
    return expm1(x) / lam;
}

void flow_map_quick_bounds(const flow_map *s, const double *x0, const double *v, double d,
                           double t, double *plo, double *phi)
{
    double z[FLOW_MAXN];
    int n = s->n, N = s->n + s->m;
    for (int i = 0; i < n; i++) z[i] = x0[i];
    for (int i = 0; i < s->m; i++) z[n + i] = v[i];
    double lo = d;
    for (int i = 0; i < N; i++) lo += s->p_row[i] * z[i];
    double hi = lo;
    for (int k = 0; k < s->nreal; k++) {
        double E = exp(s->real_lam[k] * t), P = flow_phi1(s->real_lam[k], t);
        double c = 0.0, q = 0.0;
        for (int i = 0; i < N; i++) { c += s->real_cx[k][i] * z[i]; q += s->real_q[k][i] * z[i]; }
        if (c * E < c) { lo += c * E; hi += c; } else { lo += c; hi += c * E; }
        if (q * P < 0.0) lo += q * P; else hi += q * P;
    }
    for (int k = 0; k < s->ncplx; k++) {
        double A = exp(s->cplx_lr[k] * t);
        if (A < 1.0) A = 1.0;
        double cr = 0.0, ci = 0.0;
        for (int i = 0; i < N; i++) { cr += s->cplx_cr[k][i] * z[i]; ci += s->cplx_ci[k][i] * z[i]; }
        double r = hypot(cr, ci) * A;
        lo -= r;
        hi += r;
    }
    *plo = lo;
    *phi = hi;
}

/* ------------------------------------------------------------------ ModalSignal */

double flow_value(const flow_signal *g, double t)
{
    double v = g->p0;
    for (int k = 0; k < g->nex; k++) {
        const flow_term *e = &g->ex[k];
        if (e->cplx) {
            double ea = exp(e->lr * t);
            double wr = ea * cos(e->li * t), wi = ea * sin(e->li * t);
            v += e->cr * wr - e->ci * wi;
        } else {
            v += e->cr * exp(e->lr * t);
        }
    }
    for (int k = 0; k < g->nph; k++) v += g->ph_q[k] * flow_phi1(g->ph_l[k], t);
    return v;
}

void flow_scaled(const flow_signal *g, double k, double offset, flow_signal *out)
{
    *out = *g;
    out->p0 = k * g->p0 + offset;
    for (int i = 0; i < g->nex; i++) { out->ex[i].cr = k * g->ex[i].cr; out->ex[i].ci = k * g->ex[i].ci; }
    for (int i = 0; i < g->nph; i++) out->ph_q[i] = k * g->ph_q[i];
}

void flow_derivative(const flow_signal *g, flow_signal *out)
{
    flow_signal d;
    d.p0 = 0.0;
    d.nex = d.nph = 0;
    for (int i = 0; i < g->nex; i++) {
        const flow_term *e = &g->ex[i];
        if (e->lr == 0.0 && e->li == 0.0) continue;
        flow_term *t = &d.ex[d.nex++];
        *t = *e;
        if (e->cplx) {
            t->cr = e->cr * e->lr - e->ci * e->li;
            t->ci = e->cr * e->li + e->ci * e->lr;
        } else {
            t->cr = e->cr * e->lr;
        }
    }
    for (int i = 0; i < g->nph && d.nex < FLOW_MAXT; i++) {
        flow_term *t = &d.ex[d.nex++];
        t->lr = g->ph_l[i]; t->li = 0.0; t->cr = g->ph_q[i]; t->ci = 0.0; t->cplx = 0;
    }
    *out = d;
}

/* flow._cos_range */
static void cos_range(double p, double q, double *lo, double *hi)
{
    if (!(q - p < TWO_PI)) { *lo = -1.0; *hi = 1.0; return; }
    double cp = cos(p), cq = cos(q);
    if (cp <= cq) { *lo = cp; *hi = cq; } else { *lo = cq; *hi = cp; }
    if (TWO_PI * ceil(p / TWO_PI) <= q) *hi = 1.0;
    if (TWO_PI * ceil((p - PI) / TWO_PI) + PI <= q) *lo = -1.0;
}

/* ModalSignal.bounds */
void flow_bounds(const flow_signal *g, double a, double b, double *plo, double *phi)
{
    double lo = g->p0, hi = g->p0;
    for (int k = 0; k < g->nex; k++) {
        const flow_term *e = &g->ex[k];
        if (e->cplx) {
            double r = hypot(e->cr, e->ci), sig = e->lr, om = e->li, ph = atan2(e->ci, e->cr);
            if (om < 0.0) { om = -om; ph = -ph; }
            double clo, chi;
            cos_range(om * a + ph, om * b + ph, &clo, &chi);
            double ea = exp(sig * a), eb = exp(sig * b);
            double emin = ea <= eb ? ea : eb, emax = ea <= eb ? eb : ea;
            lo += r * clo * (clo < 0.0 ? emax : emin);
            hi += r * chi * (chi < 0.0 ? emin : emax);
        } else {
            double ya = e->cr * exp(e->lr * a), yb = e->cr * exp(e->lr * b);
            if (ya <= yb) { lo += ya; hi += yb; } else { lo += yb; hi += ya; }
        }
    }
    for (int k = 0; k < g->nph; k++) {
        double ya = g->ph_q[k] * flow_phi1(g->ph_l[k], a), yb = g->ph_q[k] * flow_phi1(g->ph_l[k], b);
        if (ya <= yb) { lo += ya; hi += yb; } else { lo += yb; hi += ya; }
    }
    *plo = lo;
    *phi = hi;
}

void flow_chain_build(flow_chain *c)
{
    for (int k = 1; k < 6; k++) flow_derivative(&c->d[k - 1], &c->d[k]);
}

/* ModalSignal.taylor_bounds of c->d[o] (needs d[o+1..o+3]) */
static void taylor_bounds(const flow_chain *c, int o, double a, double b, double *plo, double *phi)
{
    double g0 = flow_value(&c->d[o], a), g1 = flow_value(&c->d[o + 1], a), g2 = flow_value(&c->d[o + 2], a);
    double r_lo, r_hi;
    flow_bounds(&c->d[o + 3], a, b, &r_lo, &r_hi);
    double w = b - a;
    double gw = g0 + w * (g1 + 0.5 * w * g2);
    double lo = g0 <= gw ? g0 : gw, hi = g0 <= gw ? gw : g0;
    int inside = g2 > 0.0 ? (0.0 < -g1 && -g1 < w * g2) : (0.0 < g1 && g1 < -w * g2);
    if (inside) {
        double gv = g0 - 0.5 * g1 * g1 / g2;
        if (gv < lo) lo = gv;
        if (gv > hi) hi = gv;
    }
    double cc = w * w * w / 6.0;
    *plo = lo + (r_lo < 0.0 ? r_lo : 0.0) * cc;
    *phi = hi + (r_hi > 0.0 ? r_hi : 0.0) * cc;
}

/* ModalSignal._finite */
static int sig_finite(const flow_signal *g, int order)
{
    if (!(fabs(g->p0) < INFINITY)) return 0;
    for (int i = 0; i < g->nex; i++) {
        double x = hypot(g->ex[i].cr, g->ex[i].ci), m = hypot(g->ex[i].lr, g->ex[i].li);
        for (int k = 0; k < order; k++) x *= m > 1.0 ? m : 1.0;
        if (!(x < INFINITY)) return 0;
    }
    for (int i = 0; i < g->nph; i++) {
        double x = fabs(g->ph_q[i]), m = fabs(g->ph_l[i]);
        for (int k = 0; k < order - 1; k++) x *= m > 1.0 ? m : 1.0;
        if (!(x < INFINITY)) return 0;
    }
    return 1;
}

static double time_scale(const flow_signal *g)
{
    double m = 0.0;
    for (int i = 0; i < g->nex; i++) { double a = hypot(g->ex[i].lr, g->ex[i].li); if (a > m) m = a; }
    for (int i = 0; i < g->nph; i++) { double a = fabs(g->ph_l[i]); if (a > m) m = a; }
    return m > 0.0 ? 1.0 / m : INFINITY;
}

static double tight_lower(const flow_chain *c, int o, double a, double b)
{
    double lo, hi, tlo, thi;
    flow_bounds(&c->d[o], a, b, &lo, &hi);
    if (lo > 0.0) return lo;
    taylor_bounds(c, o, a, b, &tlo, &thi);
    return lo > tlo ? lo : tlo;
}

/* ModalSignal._refine */
static double refine(const flow_chain *c, double lo, double hi, double g_hi, double rtol)
{
    const flow_signal *g = &c->d[0], *d1 = &c->d[1];
    double g_lo = flow_value(g, lo);
    double t = g_hi != g_lo ? hi - g_hi * (hi - lo) / (g_hi - g_lo) : 0.5 * (lo + hi);
    for (int it = 0; it < 200; it++) {
        if (!(lo < t && t < hi)) t = 0.5 * (lo + hi);
        double gt = flow_value(g, t);
        if (gt > 0.0) lo = t; else hi = t;
        double tol = rtol * hi;
        if (hi - lo <= tol) break;
        double dt = flow_value(d1, t);
        double tn = dt < 0.0 ? t - gt / dt : 0.5 * (lo + hi);
        if (fabs(tn - t) < 0.5 * tol) tn = gt > 0.0 ? t + tol : t - tol;
        t = tn;
    }
    return hi;
}

/* ModalSignal.first_root */
int flow_first_root(flow_chain *c, double t_end, int start_order, int max_nodes, int *found, double *root)
{
    const flow_signal *g = &c->d[0];
    const double rtol = 4.0 * EPS;
    double stk_lo[256], stk_hi[256];
    c->nodes = 0;
    *found = 0;
    if (!(t_end > 0.0)) return 0;
    double g0 = flow_value(g, 0.0);
    if (!(isfinite(g0) && sig_finite(g, 5))) return -1;
    double a = 0.0;
    double scale = time_scale(g);
    double floor_ = 8.0 * EPS * (t_end < scale ? t_end : scale);
    if (start_order == 0) {
        if (g0 <= 0.0) { *found = 1; *root = 0.0; return 0; }
    } else {
        double w_min = 1e-9 * (t_end < scale ? t_end : scale);
        double w = t_end;
        while (w > w_min && !(tight_lower(c, start_order, 0.0, w) > 0.0)) w *= 0.5;
        a = w > w_min ? w : w_min;
        if (a >= t_end) return 0;
        if (flow_value(g, a) <= 0.0) { *found = 1; *root = a; return 0; }
    }
    double g_lo, g_hi0;
    flow_bounds(g, a, t_end, &g_lo, &g_hi0);
    if (g_lo > 0.0) return 0;
    if (!isfinite(g_lo)) return -1;
    int sp = 0, nodes = 0;
    stk_lo[sp] = a; stk_hi[sp++] = t_end;
    while (sp) {
        sp--;
        double lo = stk_lo[sp], hi = stk_hi[sp];
        nodes++;
        c->nodes = nodes;
        if (nodes > max_nodes) return -1;
        double blo, bhi;
        flow_bounds(g, lo, hi, &blo, &bhi);
        if (blo > 0.0) continue;
        double g_hi = flow_value(g, hi);
        double dlo, dhi;
        flow_bounds(&c->d[1], lo, hi, &dlo, &dhi);
        if (!(dlo > 0.0 || dhi < 0.0)) {
            double tlo, thi;
            taylor_bounds(c, 0, lo, hi, &tlo, &thi);
            if (tlo > 0.0) continue;
            taylor_bounds(c, 1, lo, hi, &tlo, &thi);
            if (tlo > dlo) dlo = tlo;
            if (thi < dhi) dhi = thi;
        }
        if (dlo > 0.0) continue;
        if (dhi < 0.0) {
            if (g_hi > 0.0) continue;
            *found = 1;
            *root = refine(c, lo, hi, g_hi, rtol);
            return 0;
        }
        double res = 8.0 * EPS * hi;
        if (hi - lo <= (res > floor_ ? res : floor_)) {
            if (g_hi <= 0.0) { *found = 1; *root = hi; return 0; }
            continue;
        }
        if (sp + 2 > 256) return -1;    /* depth beyond any resolvable bisection */
        double mid = 0.5 * (lo + hi);
        stk_lo[sp] = mid; stk_hi[sp++] = hi;
        stk_lo[sp] = lo; stk_hi[sp++] = mid;
    }
    return 0;
}
