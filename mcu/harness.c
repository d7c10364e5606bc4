/* The MCU harness: filters the BROAD excerpt of data.h with one filter (an adapter: filt_*),
 * prints each sample's quaternion as the bits of four floats over semihosting, and brackets
 * each update with marker_begin()/marker_end(), whose addresses tools/mcu.py finds in the ELF
 * to count the instructions between them in QEMU's -singlestep exec trace. The same file is
 * the host build's main (HOST defined): the same adapter, the same data, printf. With
 * HARNESS_FIXED (tools/mcu_fixed.py) the data are int32 counts and the output four int32. */
#include <stdint.h>
#include <string.h>
#include "data.h"

#ifdef HARNESS_FIXED /* the fixed-point build (adapters/rfq.c): raw counts in, Q1.30 out */
typedef int32_t filt_in;
typedef int32_t filt_out;
#else
typedef float filt_in;
typedef float filt_out;
#endif
void filt_init(float rate);
void filt_input(const filt_in g[3], const filt_in a[3], const filt_in m[3]);
void filt_update(void);
void filt_output(filt_out q[4]);

#ifdef HOST
#include <stdio.h>
#define OUT(s) fputs(s, stdout)
#else
static int semihost(int op, const void *arg)
{
    register int r0 __asm__("r0") = op;
    register const void *r1 __asm__("r1") = arg;
    __asm__ volatile("bkpt 0xab" : "+r"(r0) : "r"(r1) : "memory");
    return r0;
}
#define OUT(s) semihost(0x04, s)
#endif

__attribute__((noinline)) void marker_begin(void) { __asm__ volatile(""); }
__attribute__((noinline)) void marker_end(void) { __asm__ volatile(""); }

static void hex(char *p, uint32_t v)
{
    for (int i = 7; i >= 0; i--) {
        p[i] = "0123456789abcdef"[v & 15u];
        v >>= 4;
    }
}

#define PAINT 0xC0FFEE11u

int main(void)
{
    char line[40];
    filt_out q[4];
    filt_init(RATE);
#ifndef HOST
    /* paint the stack below us, to find how deep the updates go */
    extern uint32_t _stack_limit;
    uintptr_t sp;
    __asm__ volatile("mov %0, sp" : "=r"(sp));
    uint32_t *top = (uint32_t *)(sp - 16u), *bottom = top - 8192;
    if (bottom < &_stack_limit) {
        bottom = &_stack_limit;
    }
    for (uint32_t *p = bottom; p < top; p++) {
        *p = PAINT;
    }
#endif
    for (int i = 0; i < NSAMPLES; i++) {
        filt_input(GYR[i], ACC[i], MAG[i]);
        marker_begin();
        filt_update();
        marker_end();
        filt_output(q);
        for (int j = 0; j < 4; j++) {
            uint32_t b;
            memcpy(&b, &q[j], 4);
            hex(line + 9 * j, b);
            line[9 * j + 8] = j < 3 ? ' ' : '\n';
        }
        line[36] = 0;
        OUT(line);
    }
#ifndef HOST
    uint32_t *p = bottom;
    while (p < top && *p == PAINT) {
        p++;
    }
    hex(line, (uint32_t)(sp - (uintptr_t)p));
    line[8] = '\n';
    line[9] = 0;
    OUT("stack ");
    OUT(line);
    static const int exit_args[2] = {0x20026, 0};
    semihost(0x20, exit_args); /* SYS_EXIT_EXTENDED */
    semihost(0x18, (const void *)0x20026);
#endif
    return 0;
}
