/* No filter: the harness alone (the baseline of the flash, RAM and stack figures). */
static float last[3];
void filt_init(float rate) { (void)rate; }
void filt_input(const float g[3], const float a[3], const float m[3])
{
    (void)a;
    (void)m;
    for (int i = 0; i < 3; i++) {
        last[i] = g[i];
    }
}
void filt_update(void) { }
void filt_output(float q[4])
{
    q[0] = last[0];
    q[1] = last[1];
    q[2] = last[2];
    q[3] = 0.0f;
}
