/* No filter, the fixed-point harness (-DHARNESS_FIXED) alone: the baseline of the flash,
 * RAM and stack figures of tools/mcu_fixed.py. */
#include <stdint.h>
static int32_t last[3];
void filt_init(float rate) { (void)rate; }
void filt_input(const int32_t g[3], const int32_t a[3], const int32_t m[3])
{
    (void)a;
    (void)m;
    for (int i = 0; i < 3; i++) {
        last[i] = g[i];
    }
}
void filt_update(void) { }
void filt_output(int32_t q[4])
{
    q[0] = last[0];
    q[1] = last[1];
    q[2] = last[2];
    q[3] = 0;
}
