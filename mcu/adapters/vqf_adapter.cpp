// vqf 2.x (the installed package's vqf/cpp/): VQF or (BASIC) BasicVQF, default parameters,
// VQF_SINGLE_PRECISION; output ENU (getQuat9D).
#ifdef BASIC
#include "basicvqf.hpp"
typedef BasicVQF Filter;
#else
#include "vqf.hpp"
typedef VQF Filter;
#endif
#include <new>
alignas(8) static unsigned char storage[sizeof(Filter)];
static Filter *filt;
static vqf_real_t g[3], a[3], m[3];
extern "C" {
void filt_init(float rate) { filt = new (storage) Filter(1.0f / rate); }
void filt_input(const float gi[3], const float ai[3], const float mi[3])
{
    for (int i = 0; i < 3; i++) {
        g[i] = gi[i];
        a[i] = ai[i];
        m[i] = mi[i];
    }
}
void filt_update(void) { filt->update(g, a, m); }
void filt_output(float q[4]) { filt->getQuat9D(q); }
}
