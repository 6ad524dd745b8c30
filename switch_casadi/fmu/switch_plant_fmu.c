/* FMI 2.0 model exchange of the switch-casadi plant.

   No equation of the switch is written here: the derivatives, outputs, mass-matrix factors and
   directional derivatives are C that CasADi generated from the symbolic model
   (switch_plant_model.c), and every size, index and default comes from the generated
   switch_plant_config.h. This file is the FMI plumbing around them and the supervisor, which
   follows switch_casadi/supervisor.py:

   - the throw starts (switch-on) when the largest supply magnitude rises above switch_on_voltage;
     the direction relay then takes the commanded direction (input "direction": +1 normal, -1
     reverse) and holds it until the next switch-on: every drive's armature sees relay * on *
     voltage, its screw lock holds against rotation opposite to the relay (so the end the last
     throw reached stays held), and the supervisor watches the closing blade's gap, gap_a in a
     normal throw, gap_b in a reverse one; before the first switch-on the relay is at relay_start;
   - detection when that gap <= detection_gap, closure when it is <= 0 (state events, from the
     first switch-on on);
   - the motor circuit opens cutoff_delay after closure (a time event), on an overload
     (|current| >= trip_current once trip_blanking has passed since switch-on: a time event arms
     it, a state event trips it) or throw_timeout after switch-on (a time event); it stays open
     until the supply falls back below switch_on_voltage, which re-arms the supervisor.

   The mass matrix depends on the parameters only: it is factored when they change, and each
   evaluation of the derivatives is two sparse triangular solves. */

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fmi2Functions.h"
#include "switch_plant_model.h"
#include "switch_plant_config.h"

enum { MODE_INSTANTIATED, MODE_INITIALIZATION, MODE_EVENT, MODE_CONTINUOUS, MODE_TERMINATED, MODE_ERROR };
enum { OFF_NONE, OFF_END_OF_STROKE, OFF_OVERLOAD_TRIP, OFF_TIMEOUT };
static const char* const OFF_TEXT[] = {"none", "end of stroke", "overload trip", "timeout"};

/* everything an FMU state (fmi2GetFMUstate) holds: plain values, copied as they are */
typedef struct {
    int mode;
    double time;
    double x[NX];
    double p[NP];
    double switch_on_voltage;
    double u_real[N_REAL_IN];
    int supervise;
    int on_in[N_DRIVES];
    int direction_in, relay_start, relay;   /* +1 normal, -1 reverse */
    /* the supervisor's discrete states */
    int switched_on, armed, detected, closed, motor_off, off_reason;
    double t_on, t_detected, t_closed, t_off;
} State;

typedef struct {
    State s;
    char* name;
    fmi2CallbackLogger logger;
    fmi2ComponentEnvironment env;
    int log_events, log_errors;
    /* caches, valid until what they depend on changes */
    double u[NU], D[N_D], LT[N_LT], dx[NX], y[NY], e[NE];
    int valid_mass, valid_dx, valid_y, valid_e;
    /* work space of the generated functions */
    const casadi_real** arg;
    casadi_real** res;
    casadi_int* iw;
    casadi_real* w;
} Instance;

/* ------------------------------------------------------------------ logging */

static void vsay(Instance* c, fmi2Status status, const char* category, const char* format, va_list args) {
    char text[1024], safe[2048];
    size_t i, k = 0;
    if (!c->logger || (status == fmi2OK ? !c->log_events : !c->log_errors)) return;
    vsnprintf(text, sizeof text, format, args);
    for (i = 0; text[i] && k + 2 < sizeof safe; i++) {   /* the logger reads a format string */
        if (text[i] == '%') safe[k++] = '%';
        safe[k++] = text[i];
    }
    safe[k] = 0;
    c->logger(c->env, c->name, status, category, safe);
}

static void say(Instance* c, fmi2Status status, const char* category, const char* format, ...) {
    va_list args;
    va_start(args, format);
    vsay(c, status, category, format, args);
    va_end(args);
}

/* log an error and return fmi2Error */
static fmi2Status fail(Instance* c, const char* format, ...) {
    va_list args;
    va_start(args, format);
    vsay(c, fmi2Error, "logStatusError", format, args);
    va_end(args);
    return fmi2Error;
}

static int allowed(Instance* c, const char* function, int modes) {
    if (modes & (1 << c->s.mode)) return 1;
    say(c, fmi2Error, "logStatusError", "%s is not allowed in this state of the FMU", function);
    return 0;
}
#define ANY_ACTIVE ((1 << MODE_INSTANTIATED) | (1 << MODE_INITIALIZATION) | (1 << MODE_EVENT) | (1 << MODE_CONTINUOUS))
#define SETUP ((1 << MODE_INSTANTIATED) | (1 << MODE_INITIALIZATION))
#define TUNABLE (SETUP | (1 << MODE_EVENT))
#define RUNNING ((1 << MODE_INITIALIZATION) | (1 << MODE_EVENT) | (1 << MODE_CONTINUOUS))
#define ANY (ANY_ACTIVE | (1 << MODE_TERMINATED) | (1 << MODE_ERROR))

/* ------------------------------------------------------------------ model evaluation */

typedef int (*Generated)(const casadi_real** arg, casadi_real** res, casadi_int* iw, casadi_real* w, int mem);
typedef int (*GeneratedWork)(casadi_int* n_arg, casadi_int* n_res, casadi_int* n_iw, casadi_int* n_w);

static int run(Instance* c, Generated f, const double** in, int n_in, double** out, int n_out) {
    int i;
    for (i = 0; i < n_in; i++) c->arg[i] = in[i];
    for (i = 0; i < n_out; i++) c->res[i] = out[i];
    return f(c->arg, c->res, c->iw, c->w, 0);
}

static void invalidate(Instance* c, int mass) {
    c->valid_dx = c->valid_y = c->valid_e = 0;
    if (mass) c->valid_mass = 0;
}

/* the model's input vector: FMU inputs, voltage rates held at 0, each drive's circuit open if
   its act<j>.on input is false or the supervisor has cut the motors off, every drive's
   direction the relay's */
static void model_inputs(Instance* c) {
    int k;
    int cut = c->s.supervise && c->s.motor_off;
    for (k = 0; k < NU; k++) c->u[k] = INPUT_START[k];
    for (k = 0; k < N_REAL_IN; k++) c->u[REAL_INPUT_INDEX[k]] = c->s.u_real[k];
    for (k = 0; k < N_DRIVES; k++) {
        c->u[ON_INPUT_INDEX[k]] = (c->s.on_in[k] && !cut) ? 1.0 : 0.0;
        c->u[DIRECTION_INPUT_INDEX[k]] = (double)c->s.relay;
    }
}

static int parameters_consistent(Instance* c) {
    int k;
    for (k = 0; k < N_ORDERED; k++) {
        double a = c->s.p[ORDERED[k][0]], b = c->s.p[ORDERED[k][1]];
        if (ORDERED[k][2] ? !(a < b) : !(a <= b)) {
            say(c, fmi2Error, "logStatusError", "%s = %g must be %s %s = %g", PARAM_NAME[ORDERED[k][0]], a,
                ORDERED[k][2] ? "smaller than" : "at most", PARAM_NAME[ORDERED[k][1]], b);
            return 0;
        }
    }
    return 1;
}

static int ensure_mass(Instance* c) {
    const double* in[1];
    double* out[2];
    int k;
    if (c->valid_mass) return 1;
    if (!parameters_consistent(c)) return 0;
    in[0] = c->s.p;
    out[0] = c->D;
    out[1] = c->LT;
    if (run(c, switch_plant_mass, in, 1, out, 2)) return 0;
    for (k = 0; k < N_D; k++) {
        if (!(c->D[k] > 0) || !isfinite(c->D[k])) {
            say(c, fmi2Error, "logStatusError", "the mass matrix is not positive definite with these parameters "
                "(pivot %d = %g)", k, c->D[k]);
            return 0;
        }
    }
    c->valid_mass = 1;
    return 1;
}

enum { DERIVATIVES, OUTPUTS, ENERGY };

/* the derivatives, the outputs or the energy terms at the current time, state and inputs (cached) */
static int ensure(Instance* c, int what) {
    static const char* const NAME[] = {"derivative", "output", "energy term"};
    const double* in[6];
    double* out[1];
    Generated f[3] = {switch_plant_derivatives, switch_plant_outputs, switch_plant_energy};
    double* values[3] = {c->dx, c->y, c->e};
    int* valid[3] = {&c->valid_dx, &c->valid_y, &c->valid_e};
    int size[3] = {NX, NY, NE};
    int k;
    if (*valid[what]) return 1;
    if (!ensure_mass(c)) return 0;
    model_inputs(c);
    in[0] = &c->s.time; in[1] = c->s.x; in[2] = c->u; in[3] = c->s.p; in[4] = c->D; in[5] = c->LT;
    out[0] = values[what];
    if (run(c, f[what], in, 6, out, 1)) return 0;
    for (k = 0; k < size[what]; k++) {
        if (!isfinite(values[what][k])) {
            say(c, fmi2Error, "logStatusError", "%s %d is not finite at t = %.9g s", NAME[what], k, c->s.time);
            return 0;
        }
    }
    *valid[what] = 1;
    return 1;
}

static double supply_magnitude(Instance* c) {
    double v = 0;
    int k;
    for (k = 0; k < N_DRIVES; k++) {
        double a = fabs(c->s.u_real[VOLTAGE_REAL_INPUT[k]]);
        if (a > v) v = a;
    }
    return v;
}

/* ------------------------------------------------------------------ the supervisor */

static int close_to(double t, double event) { return t >= event - 1e-9 * (1.0 + fabs(event)); }

/* the time the motor circuit opens as far as it is known now, and why */
static double scheduled_off(Instance* c, int* why) {
    State* s = &c->s;
    double off = s->t_on + s->p[P_THROW_TIMEOUT];
    *why = OFF_TIMEOUT;
    if (s->closed && s->t_closed + s->p[P_CUTOFF_DELAY] < off) {
        off = s->t_closed + s->p[P_CUTOFF_DELAY];
        *why = OFF_END_OF_STROKE;
    }
    return off;
}

/* the gap the supervisor watches: the closing blade's, by the relay (A's normal, B's reverse) */
static double closing_gap(Instance* c) { return c->y[c->s.relay > 0 ? Y_GAP_A : Y_GAP_B]; }

/* a throw has started: detection and closure are watched from the first switch-on on */
static int thrown(const State* s) { return s->t_on >= 0; }

static fmi2Status supervise(Instance* c, fmi2EventInfo* info) {
    State* s = &c->s;
    double t = s->time, v, gap, current, off;
    int why;
    if (!ensure(c, OUTPUTS)) return fmi2Error;
    v = supply_magnitude(c);
    current = c->y[Y_CURRENT];
    if (!s->switched_on && v > s->switch_on_voltage) {
        s->switched_on = 1; s->t_on = t; s->armed = 0;
        s->detected = s->closed = s->motor_off = 0; s->off_reason = OFF_NONE;
        s->t_detected = s->t_closed = s->t_off = -1;
        s->relay = s->direction_in;
        invalidate(c, 0);   /* the relay may have reversed the armature's supply */
        say(c, fmi2OK, "logEvents", "t = %.9g s: switch-on (supply %g V), %s throw", t, v,
            s->relay > 0 ? "normal" : "reverse");
    } else if (s->switched_on && v <= s->switch_on_voltage) {
        s->switched_on = 0;
        say(c, fmi2OK, "logEvents", "t = %.9g s: supply off, supervisor re-armed", t);
    }
    gap = thrown(s) ? closing_gap(c) : 1.0;   /* gaps are positions: the relay does not change them */
    if (!s->detected && gap <= s->p[P_DETECTION_GAP]) {
        s->detected = 1; s->t_detected = t;
        say(c, fmi2OK, "logEvents", "t = %.9g s: detection made (gap %g m)", t, gap);
    }
    if (!s->closed && gap <= 0) {
        s->closed = 1; s->t_closed = t;
        say(c, fmi2OK, "logEvents", "t = %.9g s: closure", t);
    }
    info->nextEventTimeDefined = fmi2False;
    if (s->supervise && s->switched_on && !s->motor_off) {
        if (!s->armed && close_to(t, s->t_on + s->p[P_TRIP_BLANKING])) s->armed = 1;
        off = scheduled_off(c, &why);
        if (s->armed && fabs(current) >= s->p[P_TRIP_CURRENT] && !close_to(t, off)) {
            off = t; why = OFF_OVERLOAD_TRIP;
        }
        if (close_to(t, off)) {
            s->motor_off = 1; s->t_off = t; s->off_reason = why;
            invalidate(c, 0);
            say(c, fmi2OK, "logEvents", "t = %.9g s: motor off (%s)", t, OFF_TEXT[why]);
        } else {
            info->nextEventTimeDefined = fmi2True;
            info->nextEventTime = s->armed ? off : fmin(off, s->t_on + s->p[P_TRIP_BLANKING]);
        }
    }
    info->newDiscreteStatesNeeded = fmi2False;
    info->terminateSimulation = fmi2False;
    info->nominalsOfContinuousStatesChanged = fmi2False;
    info->valuesOfContinuousStatesChanged = fmi2False;
    return fmi2OK;
}

/* event indicators: each changes sign where the supervisor has something to decide; one whose
   event has happened (or cannot happen) is held at 1 until the next event */
static fmi2Status indicators(Instance* c, double* z) {
    State* s = &c->s;
    int watching = thrown(s);
    if (!ensure(c, OUTPUTS)) return fmi2Error;
    z[0] = (s->closed || !watching) ? 1.0 : closing_gap(c);
    z[1] = (s->detected || !watching) ? 1.0 : closing_gap(c) - s->p[P_DETECTION_GAP];
    z[2] = (s->supervise && s->switched_on && s->armed && !s->motor_off)
        ? s->p[P_TRIP_CURRENT] - fabs(c->y[Y_CURRENT]) : 1.0;
    z[3] = supply_magnitude(c) - s->switch_on_voltage;
    return fmi2OK;
}

/* ------------------------------------------------------------------ instances */

static void defaults(State* s) {
    int k;
    memset(s, 0, sizeof *s);
    s->mode = MODE_INSTANTIATED;
    for (k = 0; k < NX; k++) s->x[k] = STATE_START[k];
    for (k = 0; k < NP; k++) s->p[k] = PARAM_START[k];
    for (k = 0; k < N_REAL_IN; k++) s->u_real[k] = INPUT_START[REAL_INPUT_INDEX[k]];
    for (k = 0; k < N_DRIVES; k++) s->on_in[k] = 1;
    s->direction_in = 1;
    s->relay_start = s->relay = RELAY_START;
    s->switch_on_voltage = SWITCH_ON_VOLTAGE_START;
    s->supervise = 1;
    s->t_on = s->t_detected = s->t_closed = s->t_off = -1;
}

static int work_space(Instance* c) {
    GeneratedWork sizes[5] = {switch_plant_mass_work, switch_plant_derivatives_work, switch_plant_outputs_work,
                               switch_plant_energy_work, switch_plant_directional_work};
    casadi_int n_arg = 0, n_res = 0, n_iw = 0, n_w = 0, a, r, i, w;
    int k;
    for (k = 0; k < 5; k++) {
        if (sizes[k](&a, &r, &i, &w)) return 0;
        if (a > n_arg) n_arg = a;
        if (r > n_res) n_res = r;
        if (i > n_iw) n_iw = i;
        if (w > n_w) n_w = w;
    }
    c->arg = (const casadi_real**)calloc((size_t)n_arg + 1, sizeof *c->arg);
    c->res = (casadi_real**)calloc((size_t)n_res + 1, sizeof *c->res);
    c->iw = (casadi_int*)calloc((size_t)n_iw + 1, sizeof *c->iw);
    c->w = (casadi_real*)calloc((size_t)n_w + 1, sizeof *c->w);
    return c->arg && c->res && c->iw && c->w;
}

FMI2_Export const char* fmi2GetTypesPlatform(void) { return fmi2TypesPlatform; }
FMI2_Export const char* fmi2GetVersion(void) { return fmi2Version; }

FMI2_Export fmi2Component fmi2Instantiate(fmi2String name, fmi2Type type, fmi2String guid, fmi2String location,
                                          const fmi2CallbackFunctions* functions, fmi2Boolean visible,
                                          fmi2Boolean logging) {
    Instance* c;
    (void)location; (void)visible;
    if (!functions || !functions->logger) return NULL;
    if (type != fmi2ModelExchange || !guid || strcmp(guid, MODEL_GUID) != 0) {
        functions->logger(functions->componentEnvironment, name, fmi2Error, "logStatusError",
                          type != fmi2ModelExchange ? "this FMU is for model exchange only"
                                                    : "the GUID does not match this FMU's modelDescription.xml");
        return NULL;
    }
    c = (Instance*)calloc(1, sizeof *c);
    if (!c) return NULL;
    c->name = (char*)malloc(strlen(name ? name : "") + 1);
    if (!c->name || !work_space(c)) {
        fmi2FreeInstance(c);
        return NULL;
    }
    strcpy(c->name, name ? name : "");
    c->logger = functions->logger;
    c->env = functions->componentEnvironment;
    c->log_events = logging ? 1 : 0;
    c->log_errors = 1;
    defaults(&c->s);
    return c;
}

FMI2_Export void fmi2FreeInstance(fmi2Component component) {
    Instance* c = (Instance*)component;
    if (!c) return;
    free((void*)c->arg); free(c->res); free(c->iw); free(c->w); free(c->name);
    free(c);
}

FMI2_Export fmi2Status fmi2SetDebugLogging(fmi2Component component, fmi2Boolean on, size_t n,
                                           const fmi2String categories[]) {
    Instance* c = (Instance*)component;
    size_t k;
    if (n == 0) {
        c->log_events = on ? 1 : 0;
        c->log_errors = 1;
        return fmi2OK;
    }
    for (k = 0; k < n; k++) {
        if (strcmp(categories[k], "logEvents") == 0) c->log_events = on ? 1 : 0;
        else if (strcmp(categories[k], "logStatusError") == 0) c->log_errors = on ? 1 : 0;
        else return fail(c, "fmi2SetDebugLogging: unknown log category %s", categories[k]);
    }
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetupExperiment(fmi2Component component, fmi2Boolean tolerance_defined, fmi2Real tolerance,
                                           fmi2Real start, fmi2Boolean stop_defined, fmi2Real stop) {
    Instance* c = (Instance*)component;
    (void)tolerance_defined; (void)tolerance; (void)stop_defined; (void)stop;
    if (!allowed(c, "fmi2SetupExperiment", 1 << MODE_INSTANTIATED)) return fmi2Error;
    c->s.time = start;
    invalidate(c, 0);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2EnterInitializationMode(fmi2Component component) {
    Instance* c = (Instance*)component;
    if (!allowed(c, "fmi2EnterInitializationMode", 1 << MODE_INSTANTIATED)) return fmi2Error;
    c->s.mode = MODE_INITIALIZATION;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2ExitInitializationMode(fmi2Component component) {
    Instance* c = (Instance*)component;
    if (!allowed(c, "fmi2ExitInitializationMode", 1 << MODE_INITIALIZATION)) return fmi2Error;
    if (!ensure_mass(c)) return fmi2Error;
    c->s.mode = MODE_EVENT;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2Terminate(fmi2Component component) {
    Instance* c = (Instance*)component;
    if (!allowed(c, "fmi2Terminate", (1 << MODE_EVENT) | (1 << MODE_CONTINUOUS))) return fmi2Error;
    c->s.mode = MODE_TERMINATED;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2Reset(fmi2Component component) {
    Instance* c = (Instance*)component;
    defaults(&c->s);
    invalidate(c, 1);
    return fmi2OK;
}

/* ------------------------------------------------------------------ get and set */

static int check_parameter(Instance* c, int k, double value) {
    double lo = PARAM_MIN[k], hi = PARAM_MAX[k];
    int below = PARAM_MIN_OPEN[k] ? !(value > lo) : !(value >= lo);
    if (!isfinite(value) || below || value > hi) {
        say(c, fmi2Error, "logStatusError", "%s = %g %s is outside the allowed range %s%g, %g]", PARAM_NAME[k], value,
            PARAM_UNIT[k], PARAM_MIN_OPEN[k] ? "(" : "[", lo, hi);
        return 0;
    }
    return 1;
}

FMI2_Export fmi2Status fmi2GetReal(fmi2Component component, const fmi2ValueReference vr[], size_t n, fmi2Real value[]) {
    Instance* c = (Instance*)component;
    State* s = &c->s;
    size_t k;
    if (!allowed(c, "fmi2GetReal", ANY)) return fmi2Error;
    for (k = 0; k < n; k++) {
        fmi2ValueReference r = vr[k];
        if (r < VR_DX) value[k] = s->x[r - VR_X];
        else if (r < VR_P) {
            if (!ensure(c, DERIVATIVES)) return fmi2Error;
            value[k] = c->dx[r - VR_DX];
        }
        else if (r < VR_SWITCH_ON) value[k] = s->p[r - VR_P];
        else if (r == VR_SWITCH_ON) value[k] = s->switch_on_voltage;
        else if (r < VR_Y) value[k] = s->u_real[r - VR_U];
        else if (r < VR_E) {
            if (!ensure(c, OUTPUTS)) return fmi2Error;
            value[k] = c->y[r - VR_Y];
        }
        else if (r < VR_EVENT_TIMES) {
            if (!ensure(c, ENERGY)) return fmi2Error;
            value[k] = c->e[r - VR_E];
        }
        else if (r == VR_EVENT_TIMES) value[k] = s->t_on;
        else if (r == VR_EVENT_TIMES + 1) value[k] = s->t_detected;
        else if (r == VR_EVENT_TIMES + 2) value[k] = s->t_closed;
        else if (r == VR_EVENT_TIMES + 3) value[k] = s->t_off;
        else return fail(c, "fmi2GetReal: no Real variable has value reference %u", (unsigned)r);
    }
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetReal(fmi2Component component, const fmi2ValueReference vr[], size_t n,
                                   const fmi2Real value[]) {
    Instance* c = (Instance*)component;
    State* s = &c->s;
    size_t k;
    if (!allowed(c, "fmi2SetReal", ANY_ACTIVE)) return fmi2Error;
    for (k = 0; k < n; k++) {
        fmi2ValueReference r = vr[k];
        if (r < VR_DX) {
            if (!allowed(c, "fmi2SetReal of a state (after initialization: fmi2SetContinuousStates)", SETUP))
                return fmi2Error;
            s->x[r - VR_X] = value[k];
            invalidate(c, 0);
        } else if (r < VR_P) {
            return fail(c, "fmi2SetReal: value reference %u is a derivative: calculated, not settable", (unsigned)r);
        } else if (r < VR_SWITCH_ON) {
            if (!allowed(c, "fmi2SetReal of a parameter", TUNABLE) || !check_parameter(c, (int)(r - VR_P), value[k]))
                return fmi2Error;
            s->p[r - VR_P] = value[k];
            invalidate(c, 1);
        } else if (r == VR_SWITCH_ON) {
            if (!allowed(c, "fmi2SetReal of switch_on_voltage", TUNABLE)) return fmi2Error;
            if (!(value[k] >= 0) || !isfinite(value[k]))
                return fail(c, "switch_on_voltage = %g V must be >= 0", value[k]);
            s->switch_on_voltage = value[k];
        } else if (r < VR_Y) {
            int i = (int)(r - VR_U);
            if (!isfinite(value[k])) return fail(c, "fmi2SetReal: input %s = %g is not finite", REAL_INPUT_NAME[i], value[k]);
            if (!(value[k] >= REAL_INPUT_MIN[i] && value[k] <= REAL_INPUT_MAX[i]))
                return fail(c, "fmi2SetReal: input %s = %g %s is outside the allowed range [%g, %g] (the command "
                            "line's)", REAL_INPUT_NAME[i], value[k], REAL_INPUT_UNIT[i], REAL_INPUT_MIN[i],
                            REAL_INPUT_MAX[i]);
            s->u_real[i] = value[k];
            invalidate(c, 0);
        } else if (r < VR_REAL_END) {
            return fail(c, "fmi2SetReal: value reference %u is an output: calculated, not settable", (unsigned)r);
        } else {
            return fail(c, "fmi2SetReal: no Real variable has value reference %u", (unsigned)r);
        }
    }
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetBoolean(fmi2Component component, const fmi2ValueReference vr[], size_t n,
                                      fmi2Boolean value[]) {
    Instance* c = (Instance*)component;
    State* s = &c->s;
    size_t k;
    int j, any_on = 0;
    if (!allowed(c, "fmi2GetBoolean", ANY)) return fmi2Error;
    for (j = 0; j < N_DRIVES; j++) any_on |= s->on_in[j];
    for (k = 0; k < n; k++) {
        fmi2ValueReference r = vr[k];
        if (r == BVR_SUPERVISE) value[k] = s->supervise;
        else if (r < BVR_STATUS) value[k] = s->on_in[r - BVR_ON];
        else if (r == BVR_STATUS) value[k] = s->switched_on;
        else if (r == BVR_STATUS + 1) value[k] = s->detected;
        else if (r == BVR_STATUS + 2) value[k] = s->closed;
        else if (r == BVR_STATUS + 3) value[k] = any_on && !(s->supervise && s->motor_off);
        else return fail(c, "fmi2GetBoolean: no Boolean variable has value reference %u", (unsigned)r);
    }
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetBoolean(fmi2Component component, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Boolean value[]) {
    Instance* c = (Instance*)component;
    size_t k;
    if (!allowed(c, "fmi2SetBoolean", ANY_ACTIVE)) return fmi2Error;
    for (k = 0; k < n; k++) {
        fmi2ValueReference r = vr[k];
        if (r == BVR_SUPERVISE) {
            if (!allowed(c, "fmi2SetBoolean of supervise", TUNABLE)) return fmi2Error;
            c->s.supervise = value[k] ? 1 : 0;
        } else if (r < BVR_STATUS) {
            c->s.on_in[r - BVR_ON] = value[k] ? 1 : 0;
        } else {
            return fail(c, "fmi2SetBoolean: value reference %u is not a parameter or an input", (unsigned)r);
        }
        invalidate(c, 0);
    }
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetInteger(fmi2Component component, const fmi2ValueReference vr[], size_t n,
                                      fmi2Integer value[]) {
    Instance* c = (Instance*)component;
    State* s = &c->s;
    size_t k;
    if (!allowed(c, "fmi2GetInteger", ANY)) return fmi2Error;
    for (k = 0; k < n; k++) {
        fmi2ValueReference r = vr[k];
        if (r == IVR_DIRECTION) value[k] = s->direction_in;
        else if (r == IVR_RELAY_START) value[k] = s->relay_start;
        else if (r == IVR_RELAY) value[k] = s->relay;
        else if (r == IVR_OFF_REASON) value[k] = s->off_reason;
        else return fail(c, "fmi2GetInteger: no Integer variable has value reference %u", (unsigned)r);
    }
    return fmi2OK;
}

static int check_direction(Instance* c, const char* name, fmi2Integer value) {
    if (value == 1 || value == -1) return 1;
    say(c, fmi2Error, "logStatusError", "%s = %d is not a ThrowDirection: allowed 1 (normal) or -1 (reverse)", name,
        (int)value);
    return 0;
}

FMI2_Export fmi2Status fmi2SetInteger(fmi2Component component, const fmi2ValueReference vr[], size_t n,
                                      const fmi2Integer value[]) {
    Instance* c = (Instance*)component;
    State* s = &c->s;
    size_t k;
    if (!allowed(c, "fmi2SetInteger", ANY_ACTIVE)) return fmi2Error;
    for (k = 0; k < n; k++) {
        fmi2ValueReference r = vr[k];
        if (r == IVR_DIRECTION) {
            if (!check_direction(c, "direction", value[k])) return fmi2Error;
            s->direction_in = value[k];   /* the relay takes it at the next switch-on */
        } else if (r == IVR_RELAY_START) {
            if (!allowed(c, "fmi2SetInteger of relay_start (a fixed parameter)", SETUP)
                || !check_direction(c, "relay_start", value[k])) return fmi2Error;
            s->relay_start = s->relay = value[k];
            invalidate(c, 0);
        } else {
            return fail(c, "fmi2SetInteger: value reference %u is an output, not settable", (unsigned)r);
        }
    }
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetString(fmi2Component component, const fmi2ValueReference vr[], size_t n,
                                     fmi2String value[]) {
    Instance* c = (Instance*)component;
    (void)value;
    if (n == 0) return fmi2OK;
    return fail(c, "fmi2GetString: this FMU has no String variables (value reference %u)", (unsigned)vr[0]);
}

FMI2_Export fmi2Status fmi2SetString(fmi2Component component, const fmi2ValueReference vr[], size_t n,
                                     const fmi2String value[]) {
    Instance* c = (Instance*)component;
    (void)value;
    if (n == 0) return fmi2OK;
    return fail(c, "fmi2SetString: this FMU has no String variables (value reference %u)", (unsigned)vr[0]);
}

/* ------------------------------------------------------------------ FMU states */

FMI2_Export fmi2Status fmi2GetFMUstate(fmi2Component component, fmi2FMUstate* state) {
    Instance* c = (Instance*)component;
    if (!*state) *state = malloc(sizeof(State));
    if (!*state) return fail(c, "fmi2GetFMUstate: out of memory");
    memcpy(*state, &c->s, sizeof(State));
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetFMUstate(fmi2Component component, fmi2FMUstate state) {
    Instance* c = (Instance*)component;
    if (!state) return fail(c, "fmi2SetFMUstate: no state given");
    memcpy(&c->s, state, sizeof(State));
    invalidate(c, 1);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2FreeFMUstate(fmi2Component component, fmi2FMUstate* state) {
    (void)component;
    if (state) {
        free(*state);
        *state = NULL;
    }
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SerializedFMUstateSize(fmi2Component component, fmi2FMUstate state, size_t* size) {
    (void)component; (void)state;
    *size = sizeof(State) + sizeof(MODEL_GUID);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SerializeFMUstate(fmi2Component component, fmi2FMUstate state, fmi2Byte bytes[],
                                             size_t size) {
    Instance* c = (Instance*)component;
    if (size < sizeof(State) + sizeof(MODEL_GUID)) return fail(c, "fmi2SerializeFMUstate: buffer too small");
    memcpy(bytes, MODEL_GUID, sizeof(MODEL_GUID));
    memcpy(bytes + sizeof(MODEL_GUID), state, sizeof(State));
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2DeSerializeFMUstate(fmi2Component component, const fmi2Byte bytes[], size_t size,
                                               fmi2FMUstate* state) {
    Instance* c = (Instance*)component;
    if (size != sizeof(State) + sizeof(MODEL_GUID) || memcmp(bytes, MODEL_GUID, sizeof(MODEL_GUID)) != 0)
        return fail(c, "fmi2DeSerializeFMUstate: the bytes are not a state of this FMU");
    if (!*state) *state = malloc(sizeof(State));
    if (!*state) return fail(c, "fmi2DeSerializeFMUstate: out of memory");
    memcpy(*state, bytes + sizeof(MODEL_GUID), sizeof(State));
    return fmi2OK;
}

/* ------------------------------------------------------------------ directional derivatives */

FMI2_Export fmi2Status fmi2GetDirectionalDerivative(fmi2Component component, const fmi2ValueReference unknown[],
                                                    size_t n_unknown, const fmi2ValueReference known[],
                                                    size_t n_known, const fmi2Real seed[], fmi2Real value[]) {
    Instance* c = (Instance*)component;
    State* s = &c->s;
    double seed_x[NX], seed_u[NU], d_dx[NX], d_y[NY], d_e[NE];
    const double* in[8];
    double* out[3];
    size_t k;
    if (!allowed(c, "fmi2GetDirectionalDerivative", RUNNING) || !ensure_mass(c)) return fmi2Error;
    memset(seed_x, 0, sizeof seed_x);
    memset(seed_u, 0, sizeof seed_u);
    for (k = 0; k < n_known; k++) {
        fmi2ValueReference r = known[k];
        if (r < VR_DX) seed_x[r - VR_X] = seed[k];
        else if (r >= VR_U && r < VR_Y) seed_u[REAL_INPUT_INDEX[r - VR_U]] = seed[k];
        else return fail(c, "fmi2GetDirectionalDerivative: value reference %u is not a state or a Real input", (unsigned)r);
    }
    model_inputs(c);
    in[0] = &s->time; in[1] = s->x; in[2] = c->u; in[3] = s->p; in[4] = c->D; in[5] = c->LT;
    in[6] = seed_x; in[7] = seed_u;
    out[0] = d_dx; out[1] = d_y; out[2] = d_e;
    if (run(c, switch_plant_directional, in, 8, out, 3)) return fmi2Error;
    for (k = 0; k < n_unknown; k++) {
        fmi2ValueReference r = unknown[k];
        if (r >= VR_DX && r < VR_P) value[k] = d_dx[r - VR_DX];
        else if (r >= VR_Y && r < VR_E) value[k] = d_y[r - VR_Y];
        else if (r >= VR_E && r < VR_EVENT_TIMES) value[k] = d_e[r - VR_E];
        else return fail(c, "fmi2GetDirectionalDerivative: value reference %u is not a derivative "
                         "or a continuous output", (unsigned)r);
    }
    return fmi2OK;
}

/* ------------------------------------------------------------------ model exchange */

FMI2_Export fmi2Status fmi2EnterEventMode(fmi2Component component) {
    Instance* c = (Instance*)component;
    if (!allowed(c, "fmi2EnterEventMode", (1 << MODE_EVENT) | (1 << MODE_CONTINUOUS))) return fmi2Error;
    c->s.mode = MODE_EVENT;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2NewDiscreteStates(fmi2Component component, fmi2EventInfo* info) {
    Instance* c = (Instance*)component;
    if (!allowed(c, "fmi2NewDiscreteStates", 1 << MODE_EVENT)) return fmi2Error;
    return supervise(c, info);
}

FMI2_Export fmi2Status fmi2EnterContinuousTimeMode(fmi2Component component) {
    Instance* c = (Instance*)component;
    if (!allowed(c, "fmi2EnterContinuousTimeMode", 1 << MODE_EVENT)) return fmi2Error;
    c->s.mode = MODE_CONTINUOUS;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2CompletedIntegratorStep(fmi2Component component, fmi2Boolean no_set_prior,
                                                   fmi2Boolean* enter_event_mode, fmi2Boolean* terminate) {
    Instance* c = (Instance*)component;
    (void)no_set_prior;
    if (!allowed(c, "fmi2CompletedIntegratorStep", 1 << MODE_CONTINUOUS)) return fmi2Error;
    *enter_event_mode = fmi2False;
    *terminate = fmi2False;
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetTime(fmi2Component component, fmi2Real time) {
    Instance* c = (Instance*)component;
    if (!allowed(c, "fmi2SetTime", (1 << MODE_EVENT) | (1 << MODE_CONTINUOUS))) return fmi2Error;
    c->s.time = time;
    invalidate(c, 0);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2SetContinuousStates(fmi2Component component, const fmi2Real x[], size_t nx) {
    Instance* c = (Instance*)component;
    if (!allowed(c, "fmi2SetContinuousStates", (1 << MODE_EVENT) | (1 << MODE_CONTINUOUS))) return fmi2Error;
    if (nx != NX) return fail(c, "fmi2SetContinuousStates: %u states given, %d expected", (unsigned)nx, NX);
    memcpy(c->s.x, x, sizeof c->s.x);
    invalidate(c, 0);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetDerivatives(fmi2Component component, fmi2Real derivatives[], size_t nx) {
    Instance* c = (Instance*)component;
    if (!allowed(c, "fmi2GetDerivatives", RUNNING)) return fmi2Error;
    if (nx != NX) return fail(c, "fmi2GetDerivatives: %u derivatives asked for, %d exist", (unsigned)nx, NX);
    if (!ensure(c, DERIVATIVES)) return fmi2Error;
    memcpy(derivatives, c->dx, sizeof c->dx);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetEventIndicators(fmi2Component component, fmi2Real z[], size_t nz) {
    Instance* c = (Instance*)component;
    if (!allowed(c, "fmi2GetEventIndicators", RUNNING)) return fmi2Error;
    if (nz != N_EVENT_INDICATORS) return fail(c, "fmi2GetEventIndicators: %u asked for, %d exist", (unsigned)nz, N_EVENT_INDICATORS);
    return indicators(c, z);
}

FMI2_Export fmi2Status fmi2GetContinuousStates(fmi2Component component, fmi2Real x[], size_t nx) {
    Instance* c = (Instance*)component;
    if (!allowed(c, "fmi2GetContinuousStates", ANY)) return fmi2Error;
    if (nx != NX) return fail(c, "fmi2GetContinuousStates: %u states asked for, %d exist", (unsigned)nx, NX);
    memcpy(x, c->s.x, sizeof c->s.x);
    return fmi2OK;
}

FMI2_Export fmi2Status fmi2GetNominalsOfContinuousStates(fmi2Component component, fmi2Real nominal[], size_t nx) {
    Instance* c = (Instance*)component;
    if (nx != NX) return fail(c, "fmi2GetNominalsOfContinuousStates: %u states asked for, %d exist", (unsigned)nx, NX);
    memcpy(nominal, STATE_NOMINAL, sizeof STATE_NOMINAL);
    return fmi2OK;
}

/* ------------------------------------------------------------------ co-simulation: not provided */

static fmi2Status no_cs(fmi2Component component) {
    return fail((Instance*)component, "this FMU is for model exchange only");
}
FMI2_Export fmi2Status fmi2SetRealInputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                                   const fmi2Integer order[], const fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value; return no_cs(c);
}
FMI2_Export fmi2Status fmi2GetRealOutputDerivatives(fmi2Component c, const fmi2ValueReference vr[], size_t n,
                                                    const fmi2Integer order[], fmi2Real value[]) {
    (void)vr; (void)n; (void)order; (void)value; return no_cs(c);
}
FMI2_Export fmi2Status fmi2DoStep(fmi2Component c, fmi2Real t, fmi2Real h, fmi2Boolean no_set_prior) {
    (void)t; (void)h; (void)no_set_prior; return no_cs(c);
}
FMI2_Export fmi2Status fmi2CancelStep(fmi2Component c) { return no_cs(c); }
FMI2_Export fmi2Status fmi2GetStatus(fmi2Component c, const fmi2StatusKind s, fmi2Status* value) {
    (void)s; (void)value; return no_cs(c);
}
FMI2_Export fmi2Status fmi2GetRealStatus(fmi2Component c, const fmi2StatusKind s, fmi2Real* value) {
    (void)s; (void)value; return no_cs(c);
}
FMI2_Export fmi2Status fmi2GetIntegerStatus(fmi2Component c, const fmi2StatusKind s, fmi2Integer* value) {
    (void)s; (void)value; return no_cs(c);
}
FMI2_Export fmi2Status fmi2GetBooleanStatus(fmi2Component c, const fmi2StatusKind s, fmi2Boolean* value) {
    (void)s; (void)value; return no_cs(c);
}
FMI2_Export fmi2Status fmi2GetStringStatus(fmi2Component c, const fmi2StatusKind s, fmi2String* value) {
    (void)s; (void)value; return no_cs(c);
}
