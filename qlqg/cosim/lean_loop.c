/* The master's lean Jacobi loop in C: the steps of qlqg.cosim.master._lean_jacobi, same calls,
 * same order, same doubles, so the result is bitwise the one of the Python loop.
 *
 * The master (qlqg/cosim/lean_loop.py) prepares everything in Python: the FMI functions of each
 * instance (as loaded by FMPy), the value references, the result table (rows x ncol
 * doubles, row 0 already filled at initialization) and the system inputs at every t_{k+1}.
 * A step: fmi2DoStep of every component at t_k = t0 + k*h; fmi2GetReal of its Real outputs
 * straight into their columns of row k+1 (Integer and Boolean outputs recorded as numbers);
 * each input set by fmi2SetReal from the column of its source. The loop stops at the
 * first status above fmi2Warning and says where (fail[0..3]: step, component, function,
 * status). Compiled at first use with the zig C compiler (C99, -ffp-contract=off).
 */
#include <stddef.h>

typedef int (*do_step_t)(void *, double, double, int);
typedef int (*get_real_t)(void *, const unsigned *, size_t, double *);
typedef int (*get_int_t)(void *, const unsigned *, size_t, int *);
typedef int (*set_real_t)(void *, const unsigned *, size_t, const double *);

typedef struct {
    void *inst;
    do_step_t do_step;
    get_real_t get_real;
    const unsigned *real_vr;
    size_t n_real;
    int real_col;
    get_int_t get_int;       /* fmi2GetInteger, or NULL */
    const unsigned *int_vr;
    size_t n_int;
    int int_col;
    get_int_t get_bool;      /* fmi2GetBoolean (fmi2Boolean is int), or NULL */
    const unsigned *bool_vr;
    size_t n_bool;
    int bool_col;
} lean_comp;

typedef struct {
    void *inst;
    set_real_t set_real;
    unsigned vr;
    int src_col;
    int comp;
} lean_input;

enum { F_DO_STEP = 0, F_GET_REAL = 1, F_GET_INTEGER = 2, F_GET_BOOLEAN = 3, F_SET_REAL = 4 };

#define LEAN_MAX_DISCRETE 64

#if defined(_WIN32)
#define LEAN_EXPORT __declspec(dllexport)
#else
#define LEAN_EXPORT __attribute__((visibility("default")))
#endif

/* Steps k_begin <= k < k_end of n_steps (the caller runs the loop in chunks, so that Python
 * handles signals in between). Returns the number of rows filled: k_end + 1 when all went
 * well, else the rows before the failing step's (as the Python loop counts them). */
LEAN_EXPORT int lean_jacobi(const lean_comp *comps, int n_comp, const lean_input *inputs, int n_inputs,
                            const int *sys_in_col, int n_sys_in, const double *sys_in,
                            const int *sys_out_col, const int *sys_out_src, int n_sys_out,
                            double *table, int ncol, int n_steps, int k_begin, int k_end,
                            double t0, double h, double t_stop, int *fail)
{
    int buf[LEAN_MAX_DISCRETE];
    for (int k = k_begin; k < k_end; k++) {
        double t = t0 + (double)k * h;
        for (int c = 0; c < n_comp; c++) {
            int st = comps[c].do_step(comps[c].inst, t, h, 1);
            if (st > 1) {
                fail[0] = k; fail[1] = c; fail[2] = F_DO_STEP; fail[3] = st;
                return k + 1;
            }
        }
        double t_next = (k + 1 == n_steps) ? t_stop : t0 + (double)(k + 1) * h;
        double *row = table + (size_t)(k + 1) * (size_t)ncol;
        row[0] = t_next;
        for (int i = 0; i < n_sys_in; i++)
            row[sys_in_col[i]] = sys_in[(size_t)k * (size_t)n_sys_in + (size_t)i];
        for (int c = 0; c < n_comp; c++) {
            const lean_comp *p = &comps[c];
            int st;
            if (p->n_real) {
                st = p->get_real(p->inst, p->real_vr, p->n_real, row + p->real_col);
                if (st > 1) { fail[0] = k; fail[1] = c; fail[2] = F_GET_REAL; fail[3] = st; return k + 1; }
            }
            if (p->n_int) {
                st = p->get_int(p->inst, p->int_vr, p->n_int, buf);
                if (st > 1) { fail[0] = k; fail[1] = c; fail[2] = F_GET_INTEGER; fail[3] = st; return k + 1; }
                for (size_t i = 0; i < p->n_int; i++) row[p->int_col + (int)i] = (double)buf[i];
            }
            if (p->n_bool) {
                st = p->get_bool(p->inst, p->bool_vr, p->n_bool, buf);
                if (st > 1) { fail[0] = k; fail[1] = c; fail[2] = F_GET_BOOLEAN; fail[3] = st; return k + 1; }
                for (size_t i = 0; i < p->n_bool; i++) row[p->bool_col + (int)i] = buf[i] ? 1.0 : 0.0;
            }
        }
        for (int i = 0; i < n_sys_out; i++)
            row[sys_out_col[i]] = row[sys_out_src[i]];
        for (int i = 0; i < n_inputs; i++) {
            const lean_input *q = &inputs[i];
            int st = q->set_real(q->inst, &q->vr, 1, row + q->src_col);
            if (st > 1) { fail[0] = k; fail[1] = q->comp; fail[2] = F_SET_REAL; fail[3] = st; return k + 1; }
        }
    }
    return k_end + 1;
}
