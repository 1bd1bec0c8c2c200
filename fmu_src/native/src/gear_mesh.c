/* The meshes' own excitation and the mesh outputs, as fracgear.model.mesh (docs/model.md, "Mesh
 * nonlinearity"; see gear_mesh.h). Each mesh i is indexed by the roll position of its driver,
 * x_i = z theta_driver / (2 pi) + mesh_phase_i (mesh cycles; the pinion drives mesh 1, gear 3 mesh 2):
 * a rectangular stiffness wave s(x) (mean 1) and a static transmission error e(x) = sum_k A_k
 * sin(2 pi k x), k = 1..3. Uses the parameters only.
 */
#include <math.h>

#include "gear_constants.h"
#include "gear_mesh.h"

/* ---- excitation (MeshExcitation, excitations) ------------------------------------------------ */
void gear_excitations(const GearParameters *p, GearExcitation ex[2])
{
    int i;
    for (i = 0; i < 2; i++) {
        const double ratio = p->stiffness_ratio[i], contact = p->contact_ratio[i];
        const double dbl = ratio != 1.0 && 1.0 < contact && contact < 2.0 ? contact - 1.0 : 0.0;
        const double single = 1.0 / (1.0 + dbl * (ratio - 1.0));
        ex[i].shaft = i;                      /* the pinion drives mesh 1, gear 3 mesh 2 */
        ex[i].teeth = p->z[2 * i];
        ex[i].phase = p->mesh_phase[i];
        ex[i].dbl = dbl;
        ex[i].factors[0] = dbl != 0.0 ? single : 1.0;
        ex[i].factors[1] = dbl != 0.0 ? ratio * single : 1.0;
        ex[i].ste[0] = p->ste_amplitude[i];
        ex[i].ste[1] = p->ste_second[i];
        ex[i].ste[2] = p->ste_third[i];
    }
}

double gear_position(const GearExcitation *m, double theta_driver)
{
    return m->teeth * theta_driver / GEAR_TWO_PI + m->phase;
}

int gear_level(const GearExcitation *m, double x)
{
    return m->dbl > 0.0 && x - floor(x) < m->dbl;
}

double gear_error(const GearExcitation *m, double x)
{
    double e = 0.0;
    int k;
    for (k = 0; k < 3; k++)
        if (m->ste[k] != 0.0)
            e += m->ste[k] * sin(GEAR_TWO_PI * (k + 1) * x);
    return e;
}

double gear_error_slope(const GearExcitation *m, double x)
{
    double s = 0.0;
    int k;
    for (k = 0; k < 3; k++)
        if (m->ste[k] != 0.0)
            s += m->ste[k] * GEAR_TWO_PI * (k + 1) * cos(GEAR_TWO_PI * (k + 1) * x);
    return s;
}

int gear_has_ste(const GearExcitation *m)
{
    return m->ste[0] != 0.0 || m->ste[1] != 0.0 || m->ste[2] != 0.0;
}

double gear_zone(const GearExcitation *m)
{
    if (!(m->dbl > 0.0))
        return 1.0;
    return m->dbl < 1.0 - m->dbl ? m->dbl : 1.0 - m->dbl;
}

int gear_mesh_is_linear(const GearParameters *p)
{
    GearExcitation ex[2];
    int i;
    gear_excitations(p, ex);
    for (i = 0; i < 2; i++)
        if (ex[i].dbl > 0.0 || p->backlash[i] != 0.0 || gear_has_ste(&ex[i]))
            return 0;
    return 1;
}

/* ---- the static force map and the mesh outputs ----------------------------------------------- */
/* S = pinv(G) (I - M u0 u0' / m_r) (static_force_map), pinv(G) = (G'G)^-1 G' */
void gear_static_force_map(const double r[4], const double mass[3], const double u0[3], double m_r,
                           double S[2][3])
{
    const double G[3][2] = {{r[0], 0.0}, {-r[1], r[2]}, {0.0, -r[3]}};
    double GtG[2][2] = {{0, 0}, {0, 0}}, inv[2][2], pinv[2][3], share[3][3], det;
    int i, j, k;
    for (i = 0; i < 2; i++)
        for (j = 0; j < 2; j++)
            for (k = 0; k < 3; k++)
                GtG[i][j] += G[k][i] * G[k][j];
    det = GtG[0][0] * GtG[1][1] - GtG[0][1] * GtG[1][0];
    inv[0][0] = GtG[1][1] / det; inv[1][1] = GtG[0][0] / det;
    inv[0][1] = -GtG[0][1] / det; inv[1][0] = -GtG[1][0] / det;
    for (i = 0; i < 2; i++)
        for (k = 0; k < 3; k++)
            pinv[i][k] = inv[i][0] * G[k][0] + inv[i][1] * G[k][1];
    for (k = 0; k < 3; k++)
        for (j = 0; j < 3; j++)
            share[k][j] = (k == j ? 1.0 : 0.0) - mass[k] * u0[k] * u0[j] / m_r;
    for (i = 0; i < 2; i++)
        for (j = 0; j < 3; j++)
            S[i][j] = pinv[i][0] * share[0][j] + pinv[i][1] * share[1][j] + pinv[i][2] * share[2][j];
}

double gear_mesh_frequency(double teeth, double omega_driver)
{
    return teeth * fabs(omega_driver) / GEAR_TWO_PI;
}

double gear_dynamic_factor(double force, double static_force)
{
    return static_force != 0.0 ? force / static_force : 0.0;
}
