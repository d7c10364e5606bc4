/* Host build for the accuracy figures: int32 n, float32 rate, then n rows of gyr, acc, mag
 * (float32) on stdin; n float32 quaternions on stdout. The same adapter as on the chip. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
void filt_init(float rate);
void filt_input(const float g[3], const float a[3], const float m[3]);
void filt_update(void);
void filt_output(float q[4]);
int main(void)
{
    int32_t n;
    float rate, row[9], q[4];
    if (fread(&n, 4, 1, stdin) != 1 || fread(&rate, 4, 1, stdin) != 1) {
        return 1;
    }
    filt_init(rate);
    for (int32_t i = 0; i < n; i++) {
        if (fread(row, 4, 9, stdin) != 9) {
            return 1;
        }
        filt_input(row, row + 3, row + 6);
        filt_update();
        filt_output(q);
        fwrite(q, 4, 4, stdout);
    }
    return 0;
}
