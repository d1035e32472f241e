/* The Stewart platform's geometry and rigid body, shared by the plant FMU (model.c) and the
 * computed-torque controller's compiled tick (controller_service/controllers/native/ct.c):
 * rotation, leg vectors, J and its rate (Vargas (2021), eqs. (3.9) .. (3.32);
 * docs/models/stewart-kinematics.md), the rotational inertia and its partials (eqs. (3.67) ..
 * (3.71); docs/models/stewart-dynamics.md#inertia), the Christoffel C (eqs. (3.51), (3.52)) and
 * a 6x6 LU.  Frames: base frame fixed, z up; pose X = [p_x, p_y, p_z, alpha, beta, gamma] (m, rad),
 * R = Rx(alpha) Ry(beta) Rz(gamma) maps top-frame vectors into the base frame.
 * Plain C99 on arrays, no FMI types: both binaries compile platform.c with their sources. */
#ifndef STEWART_PLATFORM_H
#define STEWART_PLATFORM_H

/* Neither binary exports these: the FMU exports only the FMI functions, the controller's
 * library only its ct_* entry points. */
#if defined(__GNUC__)
#pragma GCC visibility push(hidden)
#endif

#define LEGS 6

typedef struct {
    double jac[LEGS][6];     /* J: q_dot = J X_dot */
    double length[LEGS];     /* L_i [m] */
    double rate[LEGS];       /* L_i dot = J X_dot [m/s] */
    double jdot_xdot[LEGS];  /* J_dot X_dot: leg acceleration at X_dd = 0 [m/s2] */
    double up[LEGS];         /* u_i,z: vertical direction cosine of each leg */
} Kinematics;

static inline void mat3_vec(const double a[3][3], const double v[3], double out[3]) {
    int i;
    for (i = 0; i < 3; i++) out[i] = a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2];
}

static inline double dot3(const double a[3], const double b[3]) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

static inline void cross3(const double a[3], const double b[3], double out[3]) {
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

/* LU factorisation of the 6x6 matrix a in place, with partial pivoting (row i of the
 * factors came from row pivot[i]).  Returns nonzero if a is singular. */
int lu6(double a[6][6], int pivot[6]);

/* x = a^-1 b from the factors of lu6. */
void lu6_solve(const double lu[6][6], const int pivot[6], const double b[6], double x[6]);

/* R (eq. (3.9)) and the three rotation axes in the base frame, e_x, Rx e_y and Rx Ry e_z:
 * d(R T)/d(angle j) = axis_j x (R T), so that omega = sum_j axis_j angle_j_dot. */
void platform_rotation(const double X[6], double R[3][3], double axis[3][3]);

/* Leg lengths, J, leg rates and J_dot X_dot of pose X moving at Xd (eqs. (3.12) .. (3.32)), from
 * the base joints B_i (base frame) and top joints T_i (top frame) [m]. */
void platform_kinematics(const double base[LEGS][3], const double top[LEGS][3], const double X[6],
                         const double Xd[6], Kinematics *k);

/* The matrix J_dot along Xd, q_dd = J X_dd + J_dot X_dot (Appendix D), in the axis form of
 * platform_kinematics; also J (either may be NULL) and the leg lengths L (may be NULL). */
void platform_jacobian_dot(const double base[LEGS][3], const double top[LEGS][3], const double X[6],
                           const double Xd[6], double L[LEGS], double jac[LEGS][6], double jdot[LEGS][6]);

/* Rotational block of M (eq. (3.67)) [kg m2] at (beta, gamma) [rad] for principal inertias
 * Ix, Iy, Iz, and its partial derivatives with respect to beta, gamma (eqs. (3.69) .. (3.71)). */
void platform_rotational_inertia(double Ix, double Iy, double Iz, double beta, double gamma, double mr[3][3],
                                 double db[3][3], double dg[3][3]);

/* Rotational block of C(X, X_dot) (eqs. (3.51), (3.52)): c_ij = sum_k c_ijk w_k with the
 * Christoffel symbols of the partials db, dg of platform_rotational_inertia, w the angle
 * rates [rad/s]; M_dot - 2C is skew-symmetric. */
void platform_coriolis(const double db[3][3], const double dg[3][3], const double w[3], double c[3][3]);

#if defined(__GNUC__)
#pragma GCC visibility pop
#endif

#endif
