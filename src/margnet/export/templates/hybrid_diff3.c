/* a - b, for the other filters' accelerations minus the base's */
static void hyb_diff3(const float a[3], const float b[3], float out[3])
{
    for (int j = 0; j < 3; ++j) {
        out[j] = a[j] - b[j];
    }
}

