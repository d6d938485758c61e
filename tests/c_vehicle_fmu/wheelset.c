/*
 * One wheelset on one rail, as an FMI 2.0 co-simulation FMU written in plain C.
 *
 * Test double for the swap test (issue 5, item 5): a vehicle that is not made with pythonfmu
 * but honours the project's wheel-rail interface, so that the master and the track FMU can be
 * shown to rely on that interface only. Built by tests/c_vehicle_fmu/build.py with the FMI 2.0
 * headers shipped in fmpy/c-code.
 *
 * Model (z positive downward, SI units, force positive in compression), the paper's Eqs. 1-2
 * reduced to one wheel:
 *
 *   sprung_mass   sprung_z''  = sprung_mass g + carbody_load - S
 *   unsprung_mass wheel_z''   = unsprung_mass g + S - F
 *   S = primary_stiffness (sprung_z - wheel_z) + primary_damping (sprung_vz - wheel_vz)
 *   F = hertz_constant max(wheel_z - rail_z, 0)^1.5                       (Hertz, Eq. 2)
 *
 * Interface: inputs contact[1].rail_z (m), contact[1].rail_vz (m/s) are the rail under the
 * wheel at the END of the coming communication step (the project master's convention); the
 * values at the start are those of the previous step, kept in the state, and within the step
 * the rail follows the cubic Hermite curve between the two. Outputs contact[1].x (m) and
 * contact[1].force (N) refer to the FMU's current time and the rail there, so setting inputs
 * after initialisation changes no output before the next fmi2DoStep.
 *
 * Initialisation: in initialisation mode the rail inputs are the rail at the start time and
 * the outputs describe the static equilibrium on it (the force equals the wheel load);
 * leaving initialisation mode fixes that equilibrium as the initial state.
 *
 * Integration: classical RK4 with equal substeps, ceil(H / max_substep) of them for a step H,
 * max_substep = 0.1 / omega_bound where omega_bound bounds the largest natural frequency of
 * the model linearised at four times the wheel load (the trace of M^-1 K bounds the largest
 * squared frequency of the undamped system) plus the damping rates. A fixed substep count per
 * step makes the step a smooth function of its inputs, as an iterating master needs.
 *
 * Held-input variant (compiled with -DHOLD_INPUTS, issue 12): the FMU behaves like most FMI
 * 2.0 FMUs instead. The rail inputs are held constant over the step at the value they were
 * given, and the outputs refer to the state and the inputs as last set (the contact force has
 * direct feedthrough from contact[1].rail_z); no value of a previous step is used.
 *
 * Input-derivative variant (-DHOLD_INPUTS -DINPUT_DERIVATIVES, canInterpolateInputs = true):
 * as the held variant, but fmi2SetRealInputDerivatives (order 1) gives the rail a slope: over
 * the step the rail is rail_z + slope (t - t_n), and after the step the input is advanced to
 * its extrapolated value at the new time, so the outputs refer to it. fmi2SetReal of the rail
 * resets its slope to zero (a master that sets values only gets the held variant).
 *
 * A step that cannot be done (wrong communication point, non-finite inputs, blow-up) returns
 * fmi2Discard and leaves the state at the start of the step. fmi2Get/Set/FreeFMUstate copy
 * the whole state, so one saved state can be restored any number of times.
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
    VR_SPEED,
    VR_FIRST_WHEEL_POSITION,
    VR_UNSPRUNG_MASS,
    VR_SPRUNG_MASS,
    VR_CARBODY_LOAD,
    VR_PRIMARY_STIFFNESS,
    VR_PRIMARY_DAMPING,
    VR_HERTZ_CONSTANT,
    VR_GRAVITY,
    PARAMETER_COUNT, /* the parameters are the value references below this one */
    VR_WHEEL_LOAD = PARAMETER_COUNT,
    VR_MAX_SUBSTEP,
    VR_RAIL_Z,
    VR_RAIL_VZ,
    VR_CONTACT_X,
    VR_CONTACT_FORCE,
    VR_CONTACT_COMPRESSION,
    VR_WHEEL_Z,
    VR_WHEEL_VZ,
    VR_SPRUNG_Z,
    VR_SPRUNG_VZ,
    VARIABLE_COUNT
};

enum { WHEEL_Z, WHEEL_VZ, SPRUNG_Z, SPRUNG_VZ, STATE_SIZE };


#define SUBSTEP_RATIO 0.1          /* bound on h * omega_bound for the RK4 substep h (-) */
#define STIFFNESS_LOAD_FACTOR 4.0  /* load multiple for the Hertz tangent in the bound (-) */
#define MAX_SUBSTEPS 1000000       /* more substeps than this in one step: discard */
#define MAX_COMPRESSION 1e-3       /* a step ending with more compression is discarded (m) */
#define TIME_TOLERANCE 1e-9        /* relative tolerance on the communication point (-) */

/* Everything fmi2GetFMUstate saves: plain data, copied with memcpy. */
typedef struct {
    double parameter[PARAMETER_COUNT];
    double rail_z_end, rail_vz_end; /* inputs as last set: the rail at the end of next step */
    double rail_z_now, rail_vz_now; /* the rail at the current time */
    double rail_z_slope;            /* input derivative d rail_z / dt (derivative variant) */
    double start_time, time;
    double state[STATE_SIZE];
    double max_substep;
    int mode;
} Snapshot;

static const double DEFAULT_PARAMETER[PARAMETER_COUNT] = {
    0.0,       /* speed, m/s */
    0.0,       /* first_wheel_position, m */
    1025.0,    /* unsprung_mass: half an X2000 wheelset (Table 1: m_w / 2), kg */
    2225.0,    /* sprung_mass: frame share of one axle box (Table 1: m_b / 4), kg */
    57633.75,  /* carbody_load: P0/2 g - (m_w/2 + m_b/4) g with P0 = 18.25 t, g = 9.81, N */
    1.45e6,    /* primary_stiffness (Table 1: k_s), N/m */
    30e3,      /* primary_damping (Table 1: c_s), N s/m */
    9.88e10,   /* hertz_constant (Hertz theory, 1.1 m wheel on a UIC60 head), N/m^1.5 */
    9.81,      /* gravity, m/s^2 */
};

#include "fmi2_common.h"

/* ------------------------------------------------------------------------------ physics */

static double wheel_load(const double *p) {
    return (p[VR_UNSPRUNG_MASS] + p[VR_SPRUNG_MASS]) * p[VR_GRAVITY] + p[VR_CARBODY_LOAD];
}

static double hertz_force(const double *p, double compression) {
    return compression > 0.0 ? p[VR_HERTZ_CONSTANT] * pow(compression, 1.5) : 0.0;
}

static void derivatives(const double *p, const double *y, double rail_z, double *dy) {
    double suspension = p[VR_PRIMARY_STIFFNESS] * (y[SPRUNG_Z] - y[WHEEL_Z]) +
                        p[VR_PRIMARY_DAMPING] * (y[SPRUNG_VZ] - y[WHEEL_VZ]);
    double contact = hertz_force(p, y[WHEEL_Z] - rail_z);
    dy[WHEEL_Z] = y[WHEEL_VZ];
    dy[WHEEL_VZ] = p[VR_GRAVITY] + (suspension - contact) / p[VR_UNSPRUNG_MASS];
    dy[SPRUNG_Z] = y[SPRUNG_VZ];
    dy[SPRUNG_VZ] = p[VR_GRAVITY] + (p[VR_CARBODY_LOAD] - suspension) / p[VR_SPRUNG_MASS];
}

/* Static equilibrium on a rail at rail_z: the contact carries the wheel load. */
static void static_equilibrium(const double *p, double rail_z, double *y) {
    double compression = pow(wheel_load(p) / p[VR_HERTZ_CONSTANT], 2.0 / 3.0);
    double suspension = p[VR_SPRUNG_MASS] * p[VR_GRAVITY] + p[VR_CARBODY_LOAD];
    y[WHEEL_Z] = rail_z + compression;
    y[WHEEL_VZ] = 0.0;
    y[SPRUNG_Z] = y[WHEEL_Z] + suspension / p[VR_PRIMARY_STIFFNESS];
    y[SPRUNG_VZ] = 0.0;
}

static double max_substep(const double *p) {
    double load = STIFFNESS_LOAD_FACTOR * wheel_load(p);
    double hertz_tangent = 1.5 * pow(p[VR_HERTZ_CONSTANT], 2.0 / 3.0) * pow(load, 1.0 / 3.0);
    double k = p[VR_PRIMARY_STIFFNESS], c = p[VR_PRIMARY_DAMPING];
    double mu = p[VR_UNSPRUNG_MASS], ms = p[VR_SPRUNG_MASS];
    double omega_squared = (hertz_tangent + k) / mu + k / ms;
    return SUBSTEP_RATIO / (sqrt(omega_squared) + c / mu + c / ms);
}

#ifndef HOLD_INPUTS
/* Rail position at the fraction s of a step of length H (cubic Hermite). */
static double rail_at(const Snapshot *m, double H, double s) {
    double z0 = m->rail_z_now, z1 = m->rail_z_end;
    double d0 = m->rail_vz_now * H, d1 = m->rail_vz_end * H;
    double c2 = 3.0 * (z1 - z0) - 2.0 * d0 - d1, c3 = 2.0 * (z0 - z1) + d0 + d1;
    return z0 + s * (d0 + s * (c2 + s * c3));
}
#endif

/* The rail under the wheel at the current time, as the outputs see it. */
static double rail_now(const Snapshot *m) {
#ifdef HOLD_INPUTS
    return m->rail_z_end; /* the input as last set */
#else
    return m->rail_z_now;
#endif
}

/* Integrate the step [time, time + H] into y_end; 0 on success, else a reason code. */
static int integrate(const Snapshot *m, double H, double *y_end, long *substeps_used) {
    const double *p = m->parameter;
    double steps = ceil(H / m->max_substep - 1e-9);
    long n, k;
    int i;
    double y[STATE_SIZE], stage[STATE_SIZE], k1[STATE_SIZE], k2[STATE_SIZE], k3[STATE_SIZE],
        k4[STATE_SIZE];
    if (steps < 1.0) steps = 1.0;
    if (steps > MAX_SUBSTEPS) return 1;
    n = (long)steps;
    *substeps_used = n;
    memcpy(y, m->state, sizeof y);
    for (k = 0; k < n; ++k) {
        /* stage times from the integer substep counter, as fractions of the step */
        double h = H / (double)n;
#ifdef HOLD_INPUTS
        /* held, or ramped with the input derivative (zero unless INPUT_DERIVATIVES) */
        double r0 = m->rail_z_end + m->rail_z_slope * h * (double)k;
        double r_mid = m->rail_z_end + m->rail_z_slope * h * (k + 0.5);
        double r1 = m->rail_z_end + m->rail_z_slope * h * (double)(k + 1);
#else
        double r0 = k == 0 ? m->rail_z_now : rail_at(m, H, (double)k / (double)n);
        double r_mid = rail_at(m, H, (k + 0.5) / (double)n);
        double r1 = k + 1 == n ? m->rail_z_end : rail_at(m, H, (double)(k + 1) / (double)n);
#endif
        derivatives(p, y, r0, k1);
        for (i = 0; i < STATE_SIZE; ++i) stage[i] = y[i] + 0.5 * h * k1[i];
        derivatives(p, stage, r_mid, k2);
        for (i = 0; i < STATE_SIZE; ++i) stage[i] = y[i] + 0.5 * h * k2[i];
        derivatives(p, stage, r_mid, k3);
        for (i = 0; i < STATE_SIZE; ++i) stage[i] = y[i] + h * k3[i];
        derivatives(p, stage, r1, k4);
        for (i = 0; i < STATE_SIZE; ++i)
            y[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]);
    }
    for (i = 0; i < STATE_SIZE; ++i)
        if (!isfinite(y[i])) return 2;
    if (y[WHEEL_Z] - m->rail_z_end > MAX_COMPRESSION) return 3;
    memcpy(y_end, y, sizeof y);
    return 0;
}

/* State at the current time: the static equilibrium until initialisation is over. */
static void current_state(const Snapshot *m, double *y) {
    if (m->mode == MODE_INSTANTIATED || m->mode == MODE_INITIALISATION)
        static_equilibrium(m->parameter, m->rail_z_now, y);
    else
        memcpy(y, m->state, sizeof m->state);
}

static const char *parameter_problem(const double *p) {
    int i;
    for (i = 0; i < PARAMETER_COUNT; ++i)
        if (!isfinite(p[i])) return "every parameter must be finite";
    if (!(p[VR_UNSPRUNG_MASS] > 0.0)) return "unsprung_mass must be > 0";
    if (!(p[VR_SPRUNG_MASS] > 0.0)) return "sprung_mass must be > 0";
    if (!(p[VR_CARBODY_LOAD] >= 0.0)) return "carbody_load must be >= 0";
    if (!(p[VR_PRIMARY_STIFFNESS] > 0.0)) return "primary_stiffness must be > 0";
    if (!(p[VR_PRIMARY_DAMPING] >= 0.0)) return "primary_damping must be >= 0";
    if (!(p[VR_HERTZ_CONSTANT] > 0.0)) return "hertz_constant must be > 0";
    if (!(p[VR_GRAVITY] > 0.0)) return "gravity must be > 0";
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
    static_equilibrium(m->now.parameter, m->now.rail_z_now, m->now.state);
    m->now.max_substep = max_substep(m->now.parameter);
    m->now.time = m->now.start_time;
    m->now.mode = MODE_STEPPING;
    LOG(m, fmi2OK, "logAll", "static wheel load %.6g N, internal substep at most %.3e s",
        wheel_load(m->now.parameter), m->now.max_substep);
    return fmi2OK;
}

static double get_variable(const Snapshot *m, fmi2ValueReference vr) {
    double y[STATE_SIZE];
    if (vr < PARAMETER_COUNT) return m->parameter[vr];
    switch (vr) {
    case VR_WHEEL_LOAD: return wheel_load(m->parameter);
    case VR_MAX_SUBSTEP: return max_substep(m->parameter);
    case VR_RAIL_Z: return m->rail_z_end;
    case VR_RAIL_VZ: return m->rail_vz_end;
    case VR_CONTACT_X:
        return m->parameter[VR_FIRST_WHEEL_POSITION] +
               m->parameter[VR_SPEED] * (m->time - m->start_time);
    default: break;
    }
    current_state(m, y);
    switch (vr) {
    case VR_CONTACT_FORCE: return hertz_force(m->parameter, y[WHEEL_Z] - rail_now(m));
    case VR_CONTACT_COMPRESSION: return y[WHEEL_Z] - rail_now(m);
    case VR_WHEEL_Z: return y[WHEEL_Z];
    case VR_WHEEL_VZ: return y[WHEEL_VZ];
    case VR_SPRUNG_Z: return y[SPRUNG_Z];
    case VR_SPRUNG_VZ: return y[SPRUNG_VZ];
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
        } else if (vr[i] == VR_RAIL_Z) {
            m->now.rail_z_end = value[i];
            m->now.rail_z_slope = 0.0;
            if (before_stepping) m->now.rail_z_now = value[i]; /* the rail at the start */
        } else if (vr[i] == VR_RAIL_VZ) {
            m->now.rail_vz_end = value[i];
            if (before_stepping) m->now.rail_vz_now = value[i];
        } else {
            LOG(m, fmi2Error, "logStatusError", "fmi2SetReal: value reference %u cannot be "
                "set now (unknown, an output, or a fixed parameter after initialisation)",
                (unsigned)vr[i]);
            return fmi2Error;
        }
    }
    return fmi2OK;
}

#ifdef INPUT_DERIVATIVES
fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[],
                                       size_t nvr, const fmi2Integer order[],
                                       const fmi2Real value[]) {
    Component *m = (Component *)c;
    size_t i;
    if (bad_component(c)) return fmi2Error;
    for (i = 0; i < nvr; ++i) {
        if (order[i] != 1 || (vr[i] != VR_RAIL_Z && vr[i] != VR_RAIL_VZ)) {
            LOG(m, fmi2Error, "logStatusError", "fmi2SetRealInputDerivatives: only first "
                "derivatives of the rail inputs, not order %d of value reference %u",
                (int)order[i], (unsigned)vr[i]);
            return fmi2Error;
        }
        /* rail_vz does not enter the Hertz contact: its slope is not needed */
        if (vr[i] == VR_RAIL_Z) m->now.rail_z_slope = value[i];
    }
    return fmi2OK;
}
#endif

fmi2Status fmi2DoStep(fmi2Component c, fmi2Real currentCommunicationPoint,
                      fmi2Real communicationStepSize, fmi2Boolean noSetFMUStatePriorToCurrentPoint) {
    Component *m = (Component *)c;
    Snapshot *s;
    double y_end[STATE_SIZE], tolerance;
    long substeps = 0;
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
    if (!(isfinite(communicationStepSize) && communicationStepSize > 0.0)) {
        LOG(m, fmi2Discard, "logStatusDiscard", "fmi2DoStep: step size %g s must be finite "
            "and positive", communicationStepSize);
        return fmi2Discard;
    }
    if (!(isfinite(s->rail_z_end) && isfinite(s->rail_vz_end))) {
        LOG(m, fmi2Discard, "logStatusDiscard", "fmi2DoStep: rail inputs %g m, %g m/s must be "
            "finite", s->rail_z_end, s->rail_vz_end);
        return fmi2Discard;
    }
    failure = integrate(s, communicationStepSize, y_end, &substeps);
    if (failure != 0) {
        LOG(m, fmi2Discard, "logStatusDiscard", "fmi2DoStep from t = %.17g s over %g s not "
            "completed (%s)", currentCommunicationPoint, communicationStepSize,
            failure == 1 ? "too many substeps" : failure == 2 ? "non-finite state"
                                                                : "compression too large");
        return fmi2Discard;
    }
    memcpy(s->state, y_end, sizeof y_end);
    s->time = currentCommunicationPoint + communicationStepSize;
#ifdef HOLD_INPUTS
    s->rail_z_end += s->rail_z_slope * communicationStepSize; /* the input at the new time */
#endif
    s->rail_z_now = s->rail_z_end;
    s->rail_vz_now = s->rail_vz_end;
    LOG(m, fmi2OK, "logAll", "step to t = %.9g s in %ld substeps", s->time, substeps);
    return fmi2OK;
}
