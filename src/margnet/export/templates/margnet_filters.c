/* margnet_filters.c: see margnet_filters.h; float32 (libm: sqrtf, atan2f, sinf, cosf). */
#include "margnet_filters.h"
#include <math.h>

#define MARGNET_G 9.81f  /* margnet.core.frames.GRAVITY_MPS2 */

static int finite3(const float v[3])
{
    return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]);
}

/* finite and not all zero: usable as a direction */
static int valid3(const float v[3])
{
    return finite3(v) && (v[0] != 0.0f || v[1] != 0.0f || v[2] != 0.0f);
}

/* normalise and pick w >= 0 (frames.quat_canonical) */
static void canonical(const float q[4], float out[4])
{
    float s = 1.0f / sqrtf(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    if (q[0] < 0.0f) {
        s = -s;
    }
    for (int i = 0; i < 4; ++i) {
        out[i] = q[i] * s;
    }
}

/* roll and pitch from gravity, yaw 0 (filters.common.quat_from_acc) */
static void quat_from_acc(const float a[3], float q[4])
{
    float roll = atan2f(a[1], a[2]);
    float pitch = atan2f(-a[0], sqrtf(a[1] * a[1] + a[2] * a[2]));
    float cr = cosf(0.5f * roll), sr = sinf(0.5f * roll);
    float cp = cosf(0.5f * pitch), sp = sinf(0.5f * pitch);
    float t[4];
    t[0] = cp * cr;
    t[1] = cp * sr;
    t[2] = sp * cr;
    t[3] = -sp * sr;
    canonical(t, q);
}

/* rotation matrix (body -> world) to quaternion, w >= 0; the branch choice of scipy's from_matrix */
static void matrix_to_quat(float R[3][3], float q[4])
{
    float tr = R[0][0] + R[1][1] + R[2][2];
    float t[4]; /* [w, x, y, z] */
    int c = 0;
    if (R[1][1] > R[c][c]) {
        c = 1;
    }
    if (R[2][2] > R[c][c]) {
        c = 2;
    }
    if (tr > R[c][c]) {
        t[0] = 1.0f + tr;
        t[1] = R[2][1] - R[1][2];
        t[2] = R[0][2] - R[2][0];
        t[3] = R[1][0] - R[0][1];
    } else {
        int i = c, j = (c + 1) % 3, k = (c + 2) % 3;
        t[1 + i] = 1.0f - tr + 2.0f * R[i][i];
        t[1 + j] = R[j][i] + R[i][j];
        t[1 + k] = R[k][i] + R[i][k];
        t[0] = R[k][j] - R[j][k];
    }
    canonical(t, q);
}

void margnet_quat_from_acc_mag(const float acc[3], const float mag[3], float q[4])
{
    /* TRIAD (filters.common.quat_from_acc_mag): up = acc, east = mag x up, north = up x east */
    float na = 1.0f / sqrtf(acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2]);
    float up[3] = {acc[0] * na, acc[1] * na, acc[2] * na};
    float e[3] = {mag[1] * up[2] - mag[2] * up[1], mag[2] * up[0] - mag[0] * up[2], mag[0] * up[1] - mag[1] * up[0]};
    float ne = sqrtf(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
    float nm = sqrtf(mag[0] * mag[0] + mag[1] * mag[1] + mag[2] * mag[2]);
    float R[3][3];
    if (!(ne > 1e-12f * nm)) {
        quat_from_acc(acc, q); /* field parallel to gravity: no heading */
        return;
    }
    for (int i = 0; i < 3; ++i) {
        e[i] /= ne;
    }
    for (int i = 0; i < 3; ++i) {
        R[0][i] = e[i];
        R[2][i] = up[i];
    }
    R[1][0] = up[1] * e[2] - up[2] * e[1];
    R[1][1] = up[2] * e[0] - up[0] * e[2];
    R[1][2] = up[0] * e[1] - up[1] * e[0];
    matrix_to_quat(R, q);
}

void margnet_quat_to_euler(const float q[4], float rpy[3])
{
    /* frames.quat_to_euler: ZYX, roll and yaw in (-pi, pi], pitch in [-pi/2, pi/2] */
    float s = 1.0f / sqrtf(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    float w = q[0] * s, x = q[1] * s, y = q[2] * s, z = q[3] * s;
    float r21 = 2.0f * (y * z + w * x), r22 = 1.0f - 2.0f * (x * x + y * y);
    float r10 = 2.0f * (x * y + w * z), r00 = 1.0f - 2.0f * (y * y + z * z);
    float r20 = 2.0f * (x * z - w * y);
    float cp = sqrtf(r00 * r00 + r10 * r10);
    rpy[1] = atan2f(-r20, cp);
    if (cp < 1e-9f) { /* gimbal lock: the yaw -+ roll combination goes to yaw */
        rpy[0] = 0.0f;
        rpy[2] = atan2f(2.0f * (w * z - x * y), 1.0f - 2.0f * (x * x + z * z));
    } else {
        rpy[0] = atan2f(r21, r22);
        rpy[2] = atan2f(r10, r00);
    }
}

void margnet_external_acc(const float q[4], const float acc[3], float out[3])
{
    /* eq. 7: R(q) A - [0, 0, g] (filters.external_acceleration) */
    float s = 1.0f / sqrtf(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]);
    float w = q[0] * s, x = q[1] * s, y = q[2] * s, z = q[3] * s;
    out[0] = (1.0f - 2.0f * (y * y + z * z)) * acc[0] + 2.0f * (x * y - w * z) * acc[1]
             + 2.0f * (x * z + w * y) * acc[2];
    out[1] = 2.0f * (x * y + w * z) * acc[0] + (1.0f - 2.0f * (x * x + z * z)) * acc[1]
             + 2.0f * (y * z - w * x) * acc[2];
    out[2] = 2.0f * (x * z - w * y) * acc[0] + 2.0f * (y * z + w * x) * acc[1]
             + (1.0f - 2.0f * (x * x + y * y)) * acc[2] - MARGNET_G;
}

/* ---- GRD (filters.grd.grd_step) ---------------------------------------------------------- */

#define MARGNET_SQRT_HALF 0.70710678f

void margnet_grd_reset(margnet_grd *f)
{
    f->init = 0;
    f->q[0] = 1.0f;
    f->q[1] = 0.0f;
    f->q[2] = 0.0f;
    f->q[3] = 0.0f;
}

static void grd_step(float q[4], const margnet_grd_cfg *c, const float g[3], const float a[3], const float m[3])
{
    float q0 = q[0], q1 = q[1], q2 = q[2], q3 = q[3];
    float gx = g[0], gy = g[1], gz = g[2];
    float qd0, qd1, qd2, qd3, r;
    if (!finite3(g)) {
        gx = 0.0f;
        gy = 0.0f;
        gz = 0.0f;
    }
    qd0 = 0.5f * (-q1 * gx - q2 * gy - q3 * gz);
    qd1 = 0.5f * (q0 * gx + q2 * gz - q3 * gy);
    qd2 = 0.5f * (q0 * gy - q1 * gz + q3 * gx);
    qd3 = 0.5f * (q0 * gz + q1 * gy - q2 * gx);
    if (valid3(a) && c->beta > 0.0f) {
        float ax, ay, az, s0, s1, s2, s3, sn;
        r = 1.0f / sqrtf(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
        ax = a[0] * r;
        ay = a[1] * r;
        az = a[2] * r;
        if (valid3(m)) {
            float mx, my, mz, hx, hy, bx, bz, fa0, fa1, fa2, fm0, fm1, fm2;
            float q0q0 = q0 * q0, q0q1 = q0 * q1, q0q2 = q0 * q2, q0q3 = q0 * q3, q1q1 = q1 * q1;
            float q1q2 = q1 * q2, q1q3 = q1 * q3, q2q2 = q2 * q2, q2q3 = q2 * q3, q3q3 = q3 * q3;
            r = 1.0f / sqrtf(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]);
            mx = m[0] * r;
            my = m[1] * r;
            mz = m[2] * r;
            hx = (mx * q0q0 - 2.0f * q0 * my * q3 + 2.0f * q0 * mz * q2 + mx * q1q1 + 2.0f * q1 * my * q2
                  + 2.0f * q1 * mz * q3 - mx * q2q2 - mx * q3q3);
            hy = (2.0f * q0 * mx * q3 + my * q0q0 - 2.0f * q0 * mz * q1 + 2.0f * q1 * mx * q2 - my * q1q1
                  + my * q2q2 + 2.0f * q2 * mz * q3 - my * q3q3);
            bx = c->field_k * sqrtf(hx * hx + hy * hy);
            bz = c->field_k * (-2.0f * q0 * mx * q2 + 2.0f * q0 * my * q1 + mz * q0q0 + 2.0f * q1 * mx * q3
                               - mz * q1q1 + 2.0f * q2 * my * q3 - mz * q2q2 + mz * q3q3);
            fa0 = 2.0f * (q1q3 - q0q2) - ax;
            fa1 = 2.0f * (q0q1 + q2q3) - ay;
            fa2 = 1.0f - 2.0f * (q1q1 + q2q2) - az;
            fm0 = bx * (0.5f - q2q2 - q3q3) + bz * (q1q3 - q0q2) - mx;
            fm1 = bx * (q1q2 - q0q3) + bz * (q0q1 + q2q3) - my;
            fm2 = bx * (q0q2 + q1q3) + bz * (0.5f - q1q1 - q2q2) - mz;
            s0 = (-2.0f * q2 * fa0 + 2.0f * q1 * fa1 - bz * q2 * fm0 + (-bx * q3 + bz * q1) * fm1 + bx * q2 * fm2);
            s1 = (2.0f * q3 * fa0 + 2.0f * q0 * fa1 - 4.0f * q1 * fa2 + bz * q3 * fm0 + (bx * q2 + bz * q0) * fm1
                  + (bx * q3 - 2.0f * bz * q1) * fm2);
            s2 = (-2.0f * q0 * fa0 + 2.0f * q3 * fa1 - 4.0f * q2 * fa2 + (-2.0f * bx * q2 - bz * q0) * fm0
                  + (bx * q1 + bz * q3) * fm1 + (bx * q0 - 2.0f * bz * q2) * fm2);
            s3 = (2.0f * q1 * fa0 + 2.0f * q2 * fa1 + (-2.0f * bx * q3 + bz * q1) * fm0
                  + (-bx * q0 + bz * q2) * fm1 + bx * q1 * fm2);
        } else {
            float fa0 = 2.0f * (q1 * q3 - q0 * q2) - ax;
            float fa1 = 2.0f * (q0 * q1 + q2 * q3) - ay;
            float fa2 = 1.0f - 2.0f * (q1 * q1 + q2 * q2) - az;
            s0 = -2.0f * q2 * fa0 + 2.0f * q1 * fa1;
            s1 = 2.0f * q3 * fa0 + 2.0f * q0 * fa1 - 4.0f * q1 * fa2;
            s2 = -2.0f * q0 * fa0 + 2.0f * q3 * fa1 - 4.0f * q2 * fa2;
            s3 = 2.0f * q1 * fa0 + 2.0f * q2 * fa1;
        }
        sn = sqrtf(s0 * s0 + s1 * s1 + s2 * s2 + s3 * s3);
        /* Python skips the step below 1e-12 (rounding noise at the exact optimum); float32 rounding
         * noise of the gradient is ~1e-7, so the same rule needs a float32-sized threshold */
        if (sn > 1e-6f) {
            sn = c->beta / sn;
            qd0 -= sn * s0;
            qd1 -= sn * s1;
            qd2 -= sn * s2;
            qd3 -= sn * s3;
        }
    }
    q0 += qd0 * c->dt;
    q1 += qd1 * c->dt;
    q2 += qd2 * c->dt;
    q3 += qd3 * c->dt;
    r = 1.0f / sqrtf(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3);
    q[0] = q0 * r;
    q[1] = q1 * r;
    q[2] = q2 * r;
    q[3] = q3 * r;
}

void margnet_grd_update(margnet_grd *f, const margnet_grd_cfg *c, const float gyr[3], const float acc[3],
                        const float mag[3], float q_enu[4])
{
    float t[4];
    if (!f->init) {
        float q0[4];
        if (!valid3(acc) || !valid3(mag)) {
            q_enu[0] = 1.0f; /* identity until a usable sample arrives */
            q_enu[1] = 0.0f;
            q_enu[2] = 0.0f;
            q_enu[3] = 0.0f;
            return;
        }
        margnet_quat_from_acc_mag(acc, mag, q0);
        /* ENU -> NWU: Rz(-90 deg) (x) q */
        f->q[0] = MARGNET_SQRT_HALF * (q0[0] + q0[3]);
        f->q[1] = MARGNET_SQRT_HALF * (q0[1] + q0[2]);
        f->q[2] = MARGNET_SQRT_HALF * (q0[2] - q0[1]);
        f->q[3] = MARGNET_SQRT_HALF * (q0[3] - q0[0]);
        f->init = 1;
    }
    grd_step(f->q, c, gyr, acc, mag);
    /* NWU -> ENU: Rz(+90 deg) (x) q, then w >= 0 */
    t[0] = MARGNET_SQRT_HALF * (f->q[0] - f->q[3]);
    t[1] = MARGNET_SQRT_HALF * (f->q[1] - f->q[2]);
    t[2] = MARGNET_SQRT_HALF * (f->q[2] + f->q[1]);
    t[3] = MARGNET_SQRT_HALF * (f->q[3] + f->q[0]);
    canonical(t, q_enu);
}

/* ---- EKF (filters.ekf.ekf_step) ---------------------------------------------------------- */

/* h = R(q)^T d and H = dh/dq (3x4) */
static void meas_jac(const float q[4], const float d[3], float h[3], float H[3][4])
{
    float w = q[0], x = q[1], y = q[2], z = q[3];
    float d0 = d[0], d1 = d[1], d2 = d[2];
    h[0] = (w * w + x * x - y * y - z * z) * d0 + 2.0f * (x * y + w * z) * d1 + 2.0f * (x * z - w * y) * d2;
    h[1] = 2.0f * (x * y - w * z) * d0 + (w * w - x * x + y * y - z * z) * d1 + 2.0f * (y * z + w * x) * d2;
    h[2] = 2.0f * (x * z + w * y) * d0 + 2.0f * (y * z - w * x) * d1 + (w * w - x * x - y * y + z * z) * d2;
    H[0][0] = 2.0f * (w * d0 + z * d1 - y * d2);
    H[0][1] = 2.0f * (x * d0 + y * d1 + z * d2);
    H[0][2] = 2.0f * (-y * d0 + x * d1 - w * d2);
    H[0][3] = 2.0f * (-z * d0 + w * d1 + x * d2);
    H[1][0] = 2.0f * (-z * d0 + w * d1 + x * d2);
    H[1][1] = 2.0f * (y * d0 - x * d1 + w * d2);
    H[1][2] = 2.0f * (x * d0 + y * d1 + z * d2);
    H[1][3] = 2.0f * (-w * d0 - z * d1 + y * d2);
    H[2][0] = 2.0f * (y * d0 - x * d1 + w * d2);
    H[2][1] = 2.0f * (z * d0 - w * d1 - x * d2);
    H[2][2] = 2.0f * (w * d0 + z * d1 - y * d2);
    H[2][3] = 2.0f * (x * d0 + y * d1 + z * d2);
}

/* one 3-row Kalman update with Psi = [H, 0] and Sigma_R = r2 I (ekf._update3) */
static void update3(float x[7], float P[7][7], float H[3][4], const float innov[3], float r2)
{
    float PHt[7][3], K[7][3];
    float s00 = r2, s01 = 0.0f, s02 = 0.0f, s11 = r2, s12 = 0.0f, s22 = r2;
    float c00, c01, c02, c11, c12, c22, idet;
    for (int i = 0; i < 7; ++i) {
        for (int j = 0; j < 3; ++j) {
            float s = 0.0f;
            for (int k = 0; k < 4; ++k) {
                s += P[i][k] * H[j][k];
            }
            PHt[i][j] = s;
        }
    }
    for (int k = 0; k < 4; ++k) {
        s00 += H[0][k] * PHt[k][0];
        s01 += H[0][k] * PHt[k][1];
        s02 += H[0][k] * PHt[k][2];
        s11 += H[1][k] * PHt[k][1];
        s12 += H[1][k] * PHt[k][2];
        s22 += H[2][k] * PHt[k][2];
    }
    c00 = s11 * s22 - s12 * s12;
    c01 = s02 * s12 - s01 * s22;
    c02 = s01 * s12 - s02 * s11;
    c11 = s00 * s22 - s02 * s02;
    c12 = s01 * s02 - s00 * s12;
    c22 = s00 * s11 - s01 * s01;
    idet = 1.0f / (s00 * c00 + s01 * c01 + s02 * c02);
    c00 *= idet;
    c01 *= idet;
    c02 *= idet;
    c11 *= idet;
    c12 *= idet;
    c22 *= idet;
    for (int i = 0; i < 7; ++i) {
        float a0 = PHt[i][0], a1 = PHt[i][1], a2 = PHt[i][2];
        K[i][0] = a0 * c00 + a1 * c01 + a2 * c02;
        K[i][1] = a0 * c01 + a1 * c11 + a2 * c12;
        K[i][2] = a0 * c02 + a1 * c12 + a2 * c22;
    }
    for (int i = 0; i < 7; ++i) {
        x[i] += K[i][0] * innov[0] + K[i][1] * innov[1] + K[i][2] * innov[2];
    }
    for (int i = 0; i < 7; ++i) {
        for (int j = 0; j < 7; ++j) {
            P[i][j] -= K[i][0] * PHt[j][0] + K[i][1] * PHt[j][1] + K[i][2] * PHt[j][2];
        }
    }
}

static void ekf_step(margnet_ekf *f, const margnet_ekf_cfg *c, const float g[3], const float a[3],
                     const float m[3], int use_mag)
{
    float *x = f->x;
    float (*P)[7] = f->P;
    float F[4][7], T[4][7], H[3][4], h[3], x0[7], innov[3];
    float w = x[0], qx = x[1], qy = x[2], qz = x[3];
    float vx = 0.0f, vy = 0.0f, vz = 0.0f, hd = 0.5f * c->dt, cq, nq, cb, r;
    int gyr_ok = finite3(g), acc_ok, mag_ok;
    if (gyr_ok) {
        vx = g[0] - x[4];
        vy = g[1] - x[5];
        vz = g[2] - x[6];
    }
    /* top four rows of Phi = [[I + dt/2 Omega(v), -dt/2 Xi(q)], [0, I]] */
    for (int i = 0; i < 4; ++i) {
        for (int j = 0; j < 7; ++j) {
            F[i][j] = i == j ? 1.0f : 0.0f;
        }
    }
    F[0][1] = -hd * vx;
    F[0][2] = -hd * vy;
    F[0][3] = -hd * vz;
    F[1][0] = hd * vx;
    F[1][2] = hd * vz;
    F[1][3] = -hd * vy;
    F[2][0] = hd * vy;
    F[2][1] = -hd * vz;
    F[2][3] = hd * vx;
    F[3][0] = hd * vz;
    F[3][1] = hd * vy;
    F[3][2] = -hd * vx;
    if (gyr_ok) {
        F[0][4] = hd * qx;
        F[0][5] = hd * qy;
        F[0][6] = hd * qz;
        F[1][4] = -hd * w;
        F[1][5] = hd * qz;
        F[1][6] = -hd * qy;
        F[2][4] = -hd * qz;
        F[2][5] = -hd * w;
        F[2][6] = hd * qx;
        F[3][4] = hd * qy;
        F[3][5] = -hd * qx;
        F[3][6] = -hd * w;
    }
    x[0] = w + hd * (-qx * vx - qy * vy - qz * vz);
    x[1] = qx + hd * (w * vx - qz * vy + qy * vz);
    x[2] = qy + hd * (qz * vx + w * vy - qx * vz);
    x[3] = qz + hd * (-qy * vx + qx * vy + w * vz);
    /* P <- Phi P Phi^T + Sigma_Q by blocks (the bias rows of Phi are [0, I]) */
    for (int i = 0; i < 4; ++i) {
        for (int j = 0; j < 7; ++j) {
            float s = 0.0f;
            for (int k = 0; k < 7; ++k) {
                s += F[i][k] * P[k][j];
            }
            T[i][j] = s;
        }
    }
    for (int i = 0; i < 4; ++i) {
        for (int j = i; j < 4; ++j) {
            float s = 0.0f;
            for (int k = 0; k < 7; ++k) {
                s += T[i][k] * F[j][k];
            }
            P[i][j] = s;
            P[j][i] = s;
        }
        for (int j = 4; j < 7; ++j) {
            P[i][j] = T[i][j];
            P[j][i] = T[i][j];
        }
    }
    /* (dt/2)^2 sigma_g^2 Xi Xi^T = (dt/2)^2 sigma_g^2 (|q|^2 I - q q^T) at the prior attitude */
    cq = hd * hd * c->qg;
    nq = w * w + qx * qx + qy * qy + qz * qz;
    x0[0] = w;
    x0[1] = qx;
    x0[2] = qy;
    x0[3] = qz;
    for (int i = 0; i < 4; ++i) {
        for (int j = 0; j < 4; ++j) {
            P[i][j] += cq * ((i == j ? nq : 0.0f) - x0[i] * x0[j]);
        }
    }
    cb = c->qb * c->dt;
    P[4][4] += cb;
    P[5][5] += cb;
    P[6][6] += cb;
    r = 1.0f / sqrtf(x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3]);
    for (int i = 0; i < 4; ++i) {
        x[i] *= r;
    }
    /* correct: acc then mag, both linearised at the predicted state x0 (= the joint update of eq. 5) */
    acc_ok = valid3(a);
    mag_ok = use_mag && valid3(m);
    if (acc_ok || mag_ok) {
        for (int i = 0; i < 7; ++i) {
            x0[i] = x[i];
        }
    }
    if (acc_ok) {
        const float up[3] = {0.0f, 0.0f, 1.0f};
        r = 1.0f / sqrtf(a[0] * a[0] + a[1] * a[1] + a[2] * a[2]);
        meas_jac(x0, up, h, H);
        for (int j = 0; j < 3; ++j) {
            innov[j] = a[j] * r - h[j];
        }
        update3(x, P, H, innov, c->ra2);
    }
    if (mag_ok) {
        r = 1.0f / sqrtf(m[0] * m[0] + m[1] * m[1] + m[2] * m[2]);
        meas_jac(x0, f->he, h, H);
        for (int j = 0; j < 3; ++j) {
            float s = h[j];
            for (int k = 0; k < 4; ++k) {
                s += H[j][k] * (x[k] - x0[k]);
            }
            innov[j] = m[j] * r - s;
        }
        update3(x, P, H, innov, c->rm2);
    }
    if (acc_ok || mag_ok) {
        r = 1.0f / sqrtf(x[0] * x[0] + x[1] * x[1] + x[2] * x[2] + x[3] * x[3]);
        for (int i = 0; i < 4; ++i) {
            x[i] *= r;
        }
        for (int i = 0; i < 7; ++i) {
            for (int j = i + 1; j < 7; ++j) {
                float s = 0.5f * (P[i][j] + P[j][i]);
                P[i][j] = s;
                P[j][i] = s;
            }
        }
    }
}

void margnet_ekf_reset(margnet_ekf *f, const margnet_ekf_cfg *c)
{
    f->init = 0;
    for (int i = 0; i < 7; ++i) {
        f->x[i] = i == 0 ? 1.0f : 0.0f;
        for (int j = 0; j < 7; ++j) {
            f->P[i][j] = 0.0f;
        }
    }
    f->he_set = c->has_mag_ref;
    for (int i = 0; i < 3; ++i) {
        f->he[i] = c->has_mag_ref ? c->mag_ref[i] : 0.0f;
    }
}

void margnet_ekf_update(margnet_ekf *f, const margnet_ekf_cfg *c, const float gyr[3], const float acc[3],
                        const float mag[3], float q_enu[4])
{
    if (!f->init) {
        float q0[4];
        if (!valid3(acc) || !valid3(mag)) {
            canonical(f->x, q_enu); /* identity until a usable sample arrives */
            return;
        }
        margnet_quat_from_acc_mag(acc, mag, q0);
        for (int i = 0; i < 7; ++i) {
            f->x[i] = i < 4 ? q0[i] : 0.0f;
            for (int j = 0; j < 7; ++j) {
                f->P[i][j] = i != j ? 0.0f : (i < 4 ? c->p0_q : c->p0_b);
            }
        }
        f->init = 1;
    }
    if (!f->he_set && valid3(mag) && valid3(acc)) {
        /* Earth-field reference [0, cos(dip), -sin(dip)] from the angle between acc and mag (ekf.earth_field_ref) */
        float d = (acc[0] * mag[0] + acc[1] * mag[1] + acc[2] * mag[2])
                  / (sqrtf(acc[0] * acc[0] + acc[1] * acc[1] + acc[2] * acc[2])
                     * sqrtf(mag[0] * mag[0] + mag[1] * mag[1] + mag[2] * mag[2]));
        d = d > 1.0f ? 1.0f : (d < -1.0f ? -1.0f : d);
        f->he[0] = 0.0f;
        f->he[1] = sqrtf(1.0f - d * d);
        f->he[2] = d;
        f->he_set = 1;
    }
    ekf_step(f, c, gyr, acc, mag, f->he_set);
    canonical(f->x, q_enu);
}
