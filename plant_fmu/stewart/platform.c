/* The Stewart platform's geometry and rigid body, shared by the plant FMU and the CT
 * controller's compiled tick (see platform.h). */
#include <math.h>

#include "platform.h"

/* ---- small linear algebra ---- */

int lu6(double a[6][6], int pivot[6]) {
    int i, j, k, p;
    for (k = 0; k < 6; k++) pivot[k] = k;
    for (k = 0; k < 6; k++) {
        p = k;
        for (i = k + 1; i < 6; i++)
            if (fabs(a[i][k]) > fabs(a[p][k])) p = i;
        if (a[p][k] == 0.0) return 1;
        if (p != k) {
            double t;
            int tp = pivot[k];
            pivot[k] = pivot[p];
            pivot[p] = tp;
            for (j = 0; j < 6; j++) {
                t = a[k][j];
                a[k][j] = a[p][j];
                a[p][j] = t;
            }
        }
        for (i = k + 1; i < 6; i++) {
            const double f = a[i][k] / a[k][k];
            a[i][k] = f;
            for (j = k + 1; j < 6; j++) a[i][j] -= f * a[k][j];
        }
    }
    return 0;
}

void lu6_solve(const double lu[6][6], const int pivot[6], const double b[6], double x[6]) {
    int i, j;
    for (i = 0; i < 6; i++) {
        double s = b[pivot[i]];
        for (j = 0; j < i; j++) s -= lu[i][j] * x[j];
        x[i] = s;
    }
    for (i = 5; i >= 0; i--) {
        double s = x[i];
        for (j = i + 1; j < 6; j++) s -= lu[i][j] * x[j];
        x[i] = s / lu[i][i];
    }
}

/* ---- kinematics (eqs. (3.1) .. (3.32)) ---- */

void platform_rotation(const double X[6], double R[3][3], double axis[3][3]) {
    const double ca = cos(X[3]), sa = sin(X[3]), cb = cos(X[4]), sb = sin(X[4]), cg = cos(X[5]), sg = sin(X[5]);
    R[0][0] = cb * cg;
    R[0][1] = -cb * sg;
    R[0][2] = sb;
    R[1][0] = ca * sg + sa * sb * cg;
    R[1][1] = ca * cg - sa * sb * sg;
    R[1][2] = -sa * cb;
    R[2][0] = sa * sg - ca * sb * cg;
    R[2][1] = sa * cg + ca * sb * sg;
    R[2][2] = ca * cb;
    axis[0][0] = 1.0;
    axis[0][1] = axis[0][2] = 0.0;
    axis[1][0] = 0.0;
    axis[1][1] = ca;
    axis[1][2] = sa;
    axis[2][0] = sb;
    axis[2][1] = -sa * cb;
    axis[2][2] = ca * cb;
}

/* omega = axis_0 w_a + axis_1 w_b + axis_2 w_g, and spin = its first two terms (what axis_2
 * turns with) */
static void body_rates(const double axis[3][3], const double w[3], double omega[3], double spin[3]) {
    int r;
    for (r = 0; r < 3; r++) {
        omega[r] = axis[0][r] * w[0] + axis[1][r] * w[1] + axis[2][r] * w[2];
        spin[r] = axis[0][r] * w[0] + axis[1][r] * w[1];
    }
}

void platform_kinematics(const double base[LEGS][3], const double top[LEGS][3], const double X[6],
                         const double Xd[6], Kinematics *k) {
    double R[3][3], axis[3][3], omega[3], omega_dot[3], spin[3], t1[3], t2[3];
    const double *w = &Xd[3];
    int i, r;
    platform_rotation(X, R, axis);
    /* omega, and its rate at zero angular accelerations: the axes turn with the frames
     * before them (axis_1 with w_a e_x, axis_2 with w_a e_x + w_b axis_1) */
    body_rates(axis, w, omega, spin);
    cross3(axis[0], axis[1], t1);
    cross3(spin, axis[2], t2);
    for (r = 0; r < 3; r++) omega_dot[r] = w[0] * w[1] * t1[r] + w[2] * t2[r];

    for (i = 0; i < LEGS; i++) {
        double rt[3], s[3], sd[3], sdd[3], u[3], lever[3], len, ud;
        mat3_vec(R, top[i], rt);
        cross3(omega, rt, t1);
        cross3(omega, t1, t2);
        cross3(omega_dot, rt, sdd);
        for (r = 0; r < 3; r++) {
            s[r] = rt[r] + X[r] - base[i][r];       /* eq. (3.12) */
            sd[r] = Xd[r] + t1[r];                  /* S_i dot */
            sdd[r] += t2[r];                        /* S_i ddot at X_dd = 0 */
        }
        len = sqrt(dot3(s, s));                     /* eq. (3.13) */
        for (r = 0; r < 3; r++) u[r] = s[r] / len;
        cross3(rt, u, lever);                       /* u . (axis x rt) = axis . (rt x u) */
        k->length[i] = len;
        k->up[i] = u[2];
        k->jac[i][0] = u[0];
        k->jac[i][1] = u[1];
        k->jac[i][2] = u[2];
        for (r = 0; r < 3; r++) k->jac[i][3 + r] = dot3(axis[r], lever);
        ud = dot3(u, sd);
        k->rate[i] = ud;
        /* L_dd = u . S_dd + (|S_d|^2 - (u . S_d)^2) / L */
        k->jdot_xdot[i] = dot3(u, sdd) + (dot3(sd, sd) - ud * ud) / len;
    }
}

void platform_jacobian_dot(const double base[LEGS][3], const double top[LEGS][3], const double X[6],
                           const double Xd[6], double L[LEGS], double jac[LEGS][6], double jdot[LEGS][6]) {
    double R[3][3], axis[3][3], axis_dot[3][3], omega[3], spin[3], ex_w[3];
    const double *w = &Xd[3];
    int i, r;
    platform_rotation(X, R, axis);
    body_rates(axis, w, omega, spin);
    for (r = 0; r < 3; r++) ex_w[r] = axis[0][r] * w[0];
    /* the axes' rates: axis_0 = e_x is fixed, axis_1 turns with w_a e_x, axis_2 with spin */
    axis_dot[0][0] = axis_dot[0][1] = axis_dot[0][2] = 0.0;
    cross3(ex_w, axis[1], axis_dot[1]);
    cross3(spin, axis[2], axis_dot[2]);
    for (i = 0; i < LEGS; i++) {
        double rt[3], rt_dot[3], s[3], sd[3], u[3], u_dot[3], lever[3], lever_dot[3], t1[3], t2[3], len, ud;
        mat3_vec(R, top[i], rt);
        cross3(omega, rt, rt_dot);                  /* d(R T_i)/dt */
        for (r = 0; r < 3; r++) {
            s[r] = rt[r] + X[r] - base[i][r];       /* eq. (3.12) */
            sd[r] = Xd[r] + rt_dot[r];              /* S_i dot */
        }
        len = sqrt(dot3(s, s));                     /* eq. (3.13) */
        for (r = 0; r < 3; r++) u[r] = s[r] / len;
        ud = dot3(u, sd);
        for (r = 0; r < 3; r++) u_dot[r] = (sd[r] - u[r] * ud) / len; /* d/dt (S_i / L_i) */
        cross3(rt, u, lever);                       /* J_i,3+j = axis_j . (R T_i x u_i) */
        cross3(rt_dot, u, t1);
        cross3(rt, u_dot, t2);
        for (r = 0; r < 3; r++) lever_dot[r] = t1[r] + t2[r];
        if (L) L[i] = len;
        for (r = 0; r < 3; r++) {
            if (jac) {
                jac[i][r] = u[r];
                jac[i][3 + r] = dot3(axis[r], lever);
            }
            jdot[i][r] = u_dot[r];
            jdot[i][3 + r] = dot3(axis_dot[r], lever) + dot3(axis[r], lever_dot);
        }
    }
}

/* ---- rigid body (eqs. (3.53) .. (3.75)) ---- */

void platform_rotational_inertia(double Ix, double Iy, double Iz, double beta, double gamma, double mr[3][3],
                                 double db[3][3], double dg[3][3]) {
    const double cb = cos(beta), sb = sin(beta), cg = cos(gamma), sg = sin(gamma);
    mr[0][0] = Ix * cb * cb * cg * cg + Iy * cb * cb * sg * sg + Iz * sb * sb;
    mr[0][1] = mr[1][0] = (Ix - Iy) * cb * cg * sg;
    mr[0][2] = mr[2][0] = Iz * sb;
    mr[1][1] = Ix * sg * sg + Iy * cg * cg;
    mr[1][2] = mr[2][1] = 0.0;
    mr[2][2] = Iz;
    db[0][0] = -2.0 * cb * sb * (Ix * cg * cg + Iy * sg * sg) + 2.0 * Iz * sb * cb;
    db[0][1] = db[1][0] = -(Ix - Iy) * sb * cg * sg;
    db[0][2] = db[2][0] = Iz * cb;
    db[1][1] = db[1][2] = db[2][1] = db[2][2] = 0.0;
    dg[0][0] = 2.0 * cb * cb * sg * cg * (Iy - Ix);
    dg[0][1] = dg[1][0] = (Ix - Iy) * cb * (cg * cg - sg * sg);
    dg[0][2] = dg[2][0] = 0.0;
    dg[1][1] = 2.0 * sg * cg * (Ix - Iy);
    dg[1][2] = dg[2][1] = dg[2][2] = 0.0;
}

void platform_coriolis(const double db[3][3], const double dg[3][3], const double w[3], double c[3][3]) {
    /* T1[i][j] = sum_k dM_ij/dX_k w_k, Dw[i][j] = sum_k dM_jk/dX_i w_k (d/dalpha = 0), and
     * c_ij = (T1[i][j] + Dw[j][i] - Dw[i][j]) / 2 */
    double dw[3][3];
    int i, j;
    for (j = 0; j < 3; j++) {
        dw[0][j] = 0.0;
        dw[1][j] = db[j][0] * w[0] + db[j][1] * w[1] + db[j][2] * w[2];
        dw[2][j] = dg[j][0] * w[0] + dg[j][1] * w[1] + dg[j][2] * w[2];
    }
    for (i = 0; i < 3; i++)
        for (j = 0; j < 3; j++) c[i][j] = 0.5 * (w[1] * db[i][j] + w[2] * dg[i][j] + dw[j][i] - dw[i][j]);
}
