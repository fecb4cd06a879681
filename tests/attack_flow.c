/* flow.c's modal form on finite matrices whose eigenvectors overflow (test support, see
 * test_native_attack.py): flow_map_init must answer -1 and write every field it reads.
 *
 * usage: attack_flow   (prints "n RC" per case; exit 0 when every case answered -1)
 * Compiled with the Plant FMU's shipped sources/flow.c, under the sanitizers and valgrind.
 */
#include <stdio.h>

#include "flow.h"

int main(void)
{
    static const double big[] = {1e200, 1.7e308};
    int bad = 0;
    for (int n = 2; n <= 4; n++)
        for (unsigned b = 0; b < sizeof big / sizeof big[0]; b++) {
            double M[FLOW_MAXS * FLOW_MAXS], G[FLOW_MAXS], a[FLOW_MAXS];
            for (int i = 0; i < n; i++) {
                for (int j = 0; j < n; j++) M[i * n + j] = (i + j) % 2 ? -big[b] : big[b];
                G[i] = 0.0;
                a[i] = 1.0;
            }
            flow_affine f;
            flow_map s;
            if (flow_affine_init(&f, n, 1, M, G)) { printf("%d init-refused\n", n); continue; }
            int rc = flow_map_init(&s, &f, a);
            double Phi[FLOW_MAXS * FLOW_MAXS], Gam[FLOW_MAXS];
            int rt = flow_transition(&f, 1.0, Phi, Gam);
            double sum = 0.0;
            for (int i = 0; i < n * n; i++) sum += Phi[i];
            /* a failed transition leaves NaN, a successful one finite or overflowed numbers */
            printf("%d %.3g map %d transition %d sum %s\n", n, big[b], rc, rt, sum == sum ? "number" : "nan");
            if (rc != -1) bad++;
        }
    return bad ? 1 : 0;
}
