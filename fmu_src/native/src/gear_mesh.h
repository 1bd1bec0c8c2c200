/* The meshes' own excitation and the mesh outputs (gear_mesh.c, as fracgear.model.mesh; docs/model.md,
 * "Mesh nonlinearity"): the stiffness wave and the static transmission error of each mesh as
 * functions of its roll position, the static force map, the mesh frequency and the dynamic factor.
 * Uses the parameters only (gear_parameters.h).
 */
#ifndef GEAR_MESH_H
#define GEAR_MESH_H

#include "gear_parameters.h"

/* Stiffness wave and transmission error of one mesh, functions of its roll position x (cycles):
 * fracgear.model.mesh.MeshExcitation. */
typedef struct {
    int shaft;          /* driving shaft (index into theta) */
    double teeth;       /* teeth of the driving gear */
    double phase;       /* x at zero driver angle */
    double dbl;         /* fraction of a cycle with two pairs in contact; 0: constant stiffness */
    double factors[2];  /* stiffness factor with one pair, with two pairs */
    double ste[3];      /* A_1, A_2, A_3 (m) */
} GearExcitation;

void gear_excitations(const GearParameters *p, GearExcitation ex[2]);
/* roll position x (mesh cycles) at driver angle theta (rad) */
double gear_position(const GearExcitation *m, double theta_driver);
/* stiffness level at x: 1 with two pairs in contact, 0 with one (always 0 when constant) */
int gear_level(const GearExcitation *m, double x);
/* static transmission error e(x) (m) and its slope de/dx (m per mesh cycle) */
double gear_error(const GearExcitation *m, double x);
double gear_error_slope(const GearExcitation *m, double x);
/* 1 when the mesh has a transmission error */
int gear_has_ste(const GearExcitation *m);
/* length (cycles) of the shorter stiffness zone; 1 when the stiffness is constant */
double gear_zone(const GearExcitation *m);

/* 1 when every mesh parameter keeps the seed's linear constant mesh (GearTrain.mesh_features() empty) */
int gear_mesh_is_linear(const GearParameters *p);

/* S (2 x 3, 1/m): the static mesh forces F_static = S tau of torques tau, S = pinv(G) (I - M u0 u0' / m_r)
 * (static_force_map) for the base radii r, the diagonal of M, the rigid mode u0 and its mass m_r */
void gear_static_force_map(const double r[4], const double mass[3], const double u0[3], double m_r,
                           double S[2][3]);
/* z |omega_driver| / (2 pi) (Hz) */
double gear_mesh_frequency(double teeth, double omega_driver);
/* F / F_static; 0 when F_static is 0 (no load to refer to) */
double gear_dynamic_factor(double force, double static_force);

#endif
