/*
 * A track-like FMU written in plain C that holds its inputs over the step (issue 12).
 *
 * Test double for the track side of the swap test: a standard FMI 2.0 co-simulation FMU that,
 * like most, uses each input at the value it was given, constant over the communication step,
 * and declares nothing about the railcosim end-of-step convention. It offers the track side of
 * the project's wheel-rail interface: inputs contact[1].x (m) and contact[1].force (N),
 * outputs contact[1].rail_z (m) and contact[1].rail_vz (m/s). Built by
 * tests/c_track_fmu/build.py with the FMI 2.0 headers shipped in fmpy/c-code.
 *
 * Model (z positive downward, SI units, force positive in compression): the rail under the
 * wheel as one mass on a rail pad on one sleeper mass on the ballast, the pad stiffness varying
 * with the wheel position over the sleeper bays (the parametric excitation of sleeper passing):
 *
 *   rail_mass    rail_z''    = F - P
 *   sleeper_mass sleeper_z'' = P - ballast_stiffness sleeper_z - ballast_damping sleeper_vz
 *   P = k(x) (rail_z - sleeper_z) + pad_damping (rail_vz - sleeper_vz)
 *   k(x) = pad_stiffness (1 + pad_stiffness_variation cos(2 pi x / sleeper_spacing))
 *
 * z is measured from the unloaded rest position. rail_z does not depend on x directly, so the
 * rail velocity under the moving wheel is rail_vz. During a step F and x are the inputs as last
 * set, held; the outputs are states, so they do not depend on the inputs (no direct
 * feedthrough) except in initialisation mode, where they give the static equilibrium under the
 * current inputs; leaving initialisation mode fixes that equilibrium as the initial state.
 *
 * Integration: classical RK4, ceil(H / max_substep) equal substeps for a step H, max_substep =
 * 0.1 / omega_bound with omega_bound^2 the trace of M^-1 K at the stiffest pad plus the damping
 * rates. A step that cannot be done (wrong communication point, non-finite inputs or state)
 * returns fmi2Discard and leaves the state at the start of the step.
 */

#include <math.h>
#include <stddef.h>
#include <string.h>

#include "fmi2Functions.h"

#ifndef MODEL_GUID
#error "compile with -DMODEL_GUID=\"{...}\" (the guid of modelDescription.xml)"
#endif

/* Value references, in the order of modelDescription.xml. */
enum {
    VR_RAIL_MASS,
    VR_PAD_STIFFNESS,
    VR_PAD_DAMPING,
    VR_SLEEPER_MASS,
    VR_BALLAST_STIFFNESS,
    VR_BALLAST_DAMPING,
    VR_PAD_STIFFNESS_VARIATION,
    VR_SLEEPER_SPACING,
    PARAMETER_COUNT, /* the parameters are the value references below this one */
    VR_MAX_SUBSTEP = PARAMETER_COUNT,
    VR_CONTACT_X,
    VR_CONTACT_FORCE,
    VR_RAIL_Z,
    VR_RAIL_VZ,
    VR_SLEEPER_Z,
    VARIABLE_COUNT
};

enum { RAIL_Z, RAIL_VZ, SLEEPER_Z, SLEEPER_VZ, STATE_SIZE };

#define SUBSTEP_RATIO 0.1      /* bound on h * omega_bound for the RK4 substep h (-) */
#define MAX_SUBSTEPS 1000000   /* more substeps than this in one step: discard */
#define TIME_TOLERANCE 1e-9    /* relative tolerance on the communication point (-) */
#define PI 3.14159265358979323846

/* Everything fmi2GetFMUstate saves: plain data, copied with memcpy. */
typedef struct {
    double parameter[PARAMETER_COUNT];
    double x, force; /* inputs as last set, held over the coming step */
    double start_time, time;
    double state[STATE_SIZE];
    double max_substep;
    int mode;
} Snapshot;

static const double DEFAULT_PARAMETER[PARAMETER_COUNT] = {
    150.0,  /* rail_mass: rail share moving with the wheel, kg */
    3.0e8,  /* pad_stiffness: mean rail pad stiffness, N/m */
    4.0e4,  /* pad_damping, N s/m */
    150.0,  /* sleeper_mass: half a sleeper, kg */
    2.0e8,  /* ballast_stiffness, N/m */
    6.0e4,  /* ballast_damping, N s/m */
    0.1,    /* pad_stiffness_variation: relative amplitude over a sleeper bay, - */
    0.65,   /* sleeper_spacing, m */
};

#include "fmi2_common.h"

/* ------------------------------------------------------------------------------ physics */

static double pad_stiffness_at(const double *p, double x) {
    return p[VR_PAD_STIFFNESS] *
           (1.0 + p[VR_PAD_STIFFNESS_VARIATION] * cos(2.0 * PI * x / p[VR_SLEEPER_SPACING]));
}

static void derivatives(const double *p, const double *y, double k_pad, double force,
                        double *dy) {
    double pad = k_pad * (y[RAIL_Z] - y[SLEEPER_Z]) +
                 p[VR_PAD_DAMPING] * (y[RAIL_VZ] - y[SLEEPER_VZ]);
    double ballast = p[VR_BALLAST_STIFFNESS] * y[SLEEPER_Z] + p[VR_BALLAST_DAMPING] * y[SLEEPER_VZ];
    dy[RAIL_Z] = y[RAIL_VZ];
    dy[RAIL_VZ] = (force - pad) / p[VR_RAIL_MASS];
    dy[SLEEPER_Z] = y[SLEEPER_VZ];
    dy[SLEEPER_VZ] = (pad - ballast) / p[VR_SLEEPER_MASS];
}

/* Static equilibrium under the force at x: pad and ballast carry it in series. */
static void static_equilibrium(const double *p, double x, double force, double *y) {
    y[SLEEPER_Z] = force / p[VR_BALLAST_STIFFNESS];
    y[RAIL_Z] = y[SLEEPER_Z] + force / pad_stiffness_at(p, x);
    y[RAIL_VZ] = 0.0;
    y[SLEEPER_VZ] = 0.0;
}

static double max_substep(const double *p) {
    double k_pad = p[VR_PAD_STIFFNESS] * (1.0 + fabs(p[VR_PAD_STIFFNESS_VARIATION]));
    double omega_squared = k_pad / p[VR_RAIL_MASS] +
                           (k_pad + p[VR_BALLAST_STIFFNESS]) / p[VR_SLEEPER_MASS];
    double rates = p[VR_PAD_DAMPING] / p[VR_RAIL_MASS] +
                   (p[VR_PAD_DAMPING] + p[VR_BALLAST_DAMPING]) / p[VR_SLEEPER_MASS];
    return SUBSTEP_RATIO / (sqrt(omega_squared) + rates);
}

/* Integrate the step [time, time + H] with the inputs held; 0 on success, else a reason. */
static int integrate(const Snapshot *m, double H, double *y_end) {
    const double *p = m->parameter;
    double steps = ceil(H / m->max_substep - 1e-9), k_pad = pad_stiffness_at(p, m->x);
    double y[STATE_SIZE], stage[STATE_SIZE], k1[STATE_SIZE], k2[STATE_SIZE], k3[STATE_SIZE],
        k4[STATE_SIZE];
    long n, k;
    int i;
    if (steps < 1.0) steps = 1.0;
    if (steps > MAX_SUBSTEPS) return 1;
    n = (long)steps;
    memcpy(y, m->state, sizeof y);
    for (k = 0; k < n; ++k) {
        double h = H / (double)n;
        derivatives(p, y, k_pad, m->force, k1);
        for (i = 0; i < STATE_SIZE; ++i) stage[i] = y[i] + 0.5 * h * k1[i];
        derivatives(p, stage, k_pad, m->force, k2);
        for (i = 0; i < STATE_SIZE; ++i) stage[i] = y[i] + 0.5 * h * k2[i];
        derivatives(p, stage, k_pad, m->force, k3);
        for (i = 0; i < STATE_SIZE; ++i) stage[i] = y[i] + h * k3[i];
        derivatives(p, stage, k_pad, m->force, k4);
        for (i = 0; i < STATE_SIZE; ++i)
            y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    for (i = 0; i < STATE_SIZE; ++i)
        if (!isfinite(y[i])) return 2;
    memcpy(y_end, y, sizeof y);
    return 0;
}

/* State at the current time: the static equilibrium until initialisation is over. */
static void current_state(const Snapshot *m, double *y) {
    if (m->mode == MODE_INSTANTIATED || m->mode == MODE_INITIALISATION)
        static_equilibrium(m->parameter, m->x, m->force, y);
    else
        memcpy(y, m->state, sizeof m->state);
}

static const char *parameter_problem(const double *p) {
    int i;
    for (i = 0; i < PARAMETER_COUNT; ++i)
        if (!isfinite(p[i])) return "every parameter must be finite";
    if (!(p[VR_RAIL_MASS] > 0.0)) return "rail_mass must be > 0";
    if (!(p[VR_SLEEPER_MASS] > 0.0)) return "sleeper_mass must be > 0";
    if (!(p[VR_PAD_STIFFNESS] > 0.0)) return "pad_stiffness must be > 0";
    if (!(p[VR_BALLAST_STIFFNESS] > 0.0)) return "ballast_stiffness must be > 0";
    if (!(p[VR_PAD_DAMPING] >= 0.0 && p[VR_BALLAST_DAMPING] >= 0.0))
        return "pad_damping and ballast_damping must be >= 0";
    if (!(fabs(p[VR_PAD_STIFFNESS_VARIATION]) < 1.0))
        return "pad_stiffness_variation must be in (-1, 1)";
    if (!(p[VR_SLEEPER_SPACING] > 0.0)) return "sleeper_spacing must be > 0";
    return NULL;
}

/* ------------------------------------------------------------ the model's FMI calls */

fmi2Status fmi2ExitInitializationMode(fmi2Component c) {
    Component *m = (Component *)c;
    const char *problem;
    if (bad_component(c)) return fmi2Error;
    problem = parameter_problem(m->now.parameter);
    if (problem != NULL) {
        LOG(m, fmi2Error, "logStatusError", "initialisation failed: %s", problem);
        return fmi2Error;
    }
    static_equilibrium(m->now.parameter, m->now.x, m->now.force, m->now.state);
    m->now.max_substep = max_substep(m->now.parameter);
    m->now.time = m->now.start_time;
    m->now.mode = MODE_STEPPING;
    LOG(m, fmi2OK, "logAll", "internal substep at most %.3e s", m->now.max_substep);
    return fmi2OK;
}

static double get_variable(const Snapshot *m, fmi2ValueReference vr) {
    double y[STATE_SIZE];
    if (vr < PARAMETER_COUNT) return m->parameter[vr];
    switch (vr) {
    case VR_MAX_SUBSTEP: return max_substep(m->parameter);
    case VR_CONTACT_X: return m->x;
    case VR_CONTACT_FORCE: return m->force;
    default: break;
    }
    current_state(m, y);
    switch (vr) {
    case VR_RAIL_Z: return y[RAIL_Z];
    case VR_RAIL_VZ: return y[RAIL_VZ];
    case VR_SLEEPER_Z: return y[SLEEPER_Z];
    default: return NAN;
    }
}

fmi2Status fmi2GetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       fmi2Real value[]) {
    Component *m = (Component *)c;
    size_t i;
    if (bad_component(c)) return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        if (vr[i] >= VARIABLE_COUNT) {
            LOG(m, fmi2Error, "logStatusError", "fmi2GetReal: no Real variable with value "
                "reference %u", (unsigned)vr[i]);
            return fmi2Error;
        }
        value[i] = get_variable(&m->now, vr[i]);
    }
    return fmi2OK;
}

fmi2Status fmi2SetReal(fmi2Component c, const fmi2ValueReference vr[], size_t nvr,
                       const fmi2Real value[]) {
    Component *m = (Component *)c;
    size_t i;
    if (bad_component(c)) return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        int before_stepping = m->now.mode == MODE_INSTANTIATED ||
                              m->now.mode == MODE_INITIALISATION;
        if (vr[i] < PARAMETER_COUNT && before_stepping) {
            m->now.parameter[vr[i]] = value[i];
        } else if (vr[i] == VR_CONTACT_X) {
            m->now.x = value[i];
        } else if (vr[i] == VR_CONTACT_FORCE) {
            m->now.force = value[i];
        } else {
            LOG(m, fmi2Error, "logStatusError", "fmi2SetReal: value reference %u cannot be "
                "set now (unknown, an output, or a fixed parameter after initialisation)",
                (unsigned)vr[i]);
            return fmi2Error;
        }
    }
    return fmi2OK;
}

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Component *m = (Component *)c;
    Snapshot *s;
    double y_end[STATE_SIZE], tolerance;
    int failure;
    (void)noSetFMUStatePriorToCurrentPoint;
    if (bad_component(c)) return fmi2Error;
    s = &m->now;
    if (s->mode != MODE_STEPPING) {
        LOG(m, fmi2Error, "logStatusError", "fmi2DoStep before the end of initialisation");
        return fmi2Error;
    }
    tolerance = TIME_TOLERANCE * fmax(1.0, fabs(s->time));
    if (!(fabs(currentCommunicationPoint - s->time) <= tolerance)) {
        LOG(m, fmi2Discard, "logStatusDiscard", "fmi2DoStep at communication point %.17g s "
            "but the FMU is at %.17g s", currentCommunicationPoint, s->time);
        return fmi2Discard;
    }
    if (!(isfinite(communicationStepSize) && communicationStepSize > 0.0 && isfinite(s->x) &&
          isfinite(s->force))) {
        LOG(m, fmi2Discard, "logStatusDiscard", "fmi2DoStep: step %g s, inputs x %g m, force "
            "%g N must be finite (and the step > 0)", communicationStepSize, s->x, s->force);
        return fmi2Discard;
    }
    failure = integrate(s, communicationStepSize, y_end);
    if (failure != 0) {
        LOG(m, fmi2Discard, "logStatusDiscard", "fmi2DoStep from t = %.17g s over %g s not "
            "completed (%s)", currentCommunicationPoint, communicationStepSize,
            failure == 1 ? "too many substeps" : "non-finite state");
        return fmi2Discard;
    }
    memcpy(s->state, y_end, sizeof y_end);
    s->time = currentCommunicationPoint + communicationStepSize;
    return fmi2OK;
}
