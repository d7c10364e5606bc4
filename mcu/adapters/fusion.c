/* x-io Fusion 1.3.3 (imufusion's C sources): FusionAhrsUpdate with its default settings at
 * the recording's rate; deg/s and g as it expects; output NWU. */
#include "Fusion.h"
static FusionAhrs ahrs;
static FusionVector g, a, m;
void filt_init(float rate)
{
    FusionAhrsSettings s = fusionAhrsDefaultSettings;
    FusionAhrsInitialise(&ahrs);
    s.sampleRate = rate;
    FusionAhrsSetSettings(&ahrs, &s);
}
void filt_input(const float gi[3], const float ai[3], const float mi[3])
{
    for (int i = 0; i < 3; i++) {
        g.array[i] = gi[i] * 57.29577951308232f;
        a.array[i] = ai[i] / 9.80665f;
        m.array[i] = mi[i];
    }
}
void filt_update(void) { FusionAhrsUpdate(&ahrs, g, a, m); }
void filt_output(float q[4])
{
    FusionQuaternion f = FusionAhrsGetQuaternion(&ahrs);
    for (int i = 0; i < 4; i++) {
        q[i] = f.array[i];
    }
}
