/* The seeded random walk of fsm_host.c over the FMI 2.0 co-simulation API (included once).
 *
 * The expected-status model is written from the FMI 2.0 standard, not from the FMU's code:
 *  - TABLE: which function may be called in which state (FMI 2.0.x, section 4.2.4, the table of
 *    the co-simulation state machine; the columns this FMU can reach: instantiated,
 *    initializationMode, stepComplete, stepFailed, terminated, error; stepInProgress and
 *    stepCanceled need an asynchronous fmi2DoStep, which these FMUs do not have);
 *  - the transitions of the state machine's figure (fmi2EnterInitializationMode,
 *    fmi2ExitInitializationMode, fmi2DoStep -> stepFailed on fmi2Discard, fmi2Terminate,
 *    fmi2Reset, fmi2SetFMUstate to the saved state) and section 2.1.3: fmi2Error from a call
 *    that may be made leads to the error state;
 *  - the FMU's documented contract where the standard leaves the answer open: a call the table
 *    rules out, or a function its capability flags rule out (fmi2CancelStep,
 *    fmi2GetDirectionalDerivative, fmi2SetRealInputDerivatives, fmi2GetRealOutputDerivatives),
 *    is refused with fmi2Error and changes nothing; a state saved in the error state is for
 *    debugging only and is not restored; a step longer than 1e5 s answers fmi2Discard; the
 *    stopTime of fmi2SetupExperiment belongs to the experiment, not to an FMU state.
 * The arguments are valid or invalid by classes far from any rounding boundary (a time off by
 * 0 or by half a step or more; a stop time k h0 ahead), so every expected status is certain.
 */

enum { S_INST = 1, S_INIT = 2, S_DONE = 4, S_FAILED = 8, S_TERM = 16, S_ERROR = 32 };
#define N_STATES 6
#define S_ALL (S_INST | S_INIT | S_DONE | S_FAILED | S_TERM | S_ERROR)
static const char *STATE_NAMES[N_STATES] = {"instantiated", "initializationMode", "stepComplete", "stepFailed",
                                            "terminated", "error"};

enum {
    f_SetDebugLogging, f_SetupExperiment, f_EnterInit, f_ExitInit, f_Terminate, f_Reset, f_GetReal, f_GetInteger,
    f_GetBoolean, f_GetString, f_SetReal, f_SetInteger, f_SetBoolean, f_SetString, f_GetFMUstate, f_SetFMUstate,
    f_FreeFMUstate, f_SerializedSize, f_Serialize, f_DeSerialize, f_GetDirectionalDerivative,
    f_SetRealInputDerivatives, f_GetRealOutputDerivatives, f_DoStep, f_CancelStep, f_GetStatus, f_GetRealStatus,
    f_GetIntegerStatus, f_GetBooleanStatus, f_GetStringStatus, f_GetTypesPlatform, f_GetVersion, N_FUNCTIONS
};

/* FMI 2.0, section 4.2.4: the states in which each function may be called ("x" or a numbered
 * footnote in the table; footnote 7/8 "for debugging only" entries count as allowed). */
static const struct { const char *name; int states; } TABLE[N_FUNCTIONS] = {
    [f_SetDebugLogging] = {"fmi2SetDebugLogging", S_ALL},
    [f_SetupExperiment] = {"fmi2SetupExperiment", S_INST},
    [f_EnterInit] = {"fmi2EnterInitializationMode", S_INST},
    [f_ExitInit] = {"fmi2ExitInitializationMode", S_INIT},
    [f_Terminate] = {"fmi2Terminate", S_DONE | S_FAILED},
    [f_Reset] = {"fmi2Reset", S_ALL},
    [f_GetReal] = {"fmi2GetReal", S_INIT | S_DONE | S_FAILED | S_TERM | S_ERROR},
    [f_GetInteger] = {"fmi2GetInteger", S_INIT | S_DONE | S_FAILED | S_TERM | S_ERROR},
    [f_GetBoolean] = {"fmi2GetBoolean", S_INIT | S_DONE | S_FAILED | S_TERM | S_ERROR},
    [f_GetString] = {"fmi2GetString", S_INIT | S_DONE | S_FAILED | S_TERM | S_ERROR},
    [f_SetReal] = {"fmi2SetReal", S_INST | S_INIT | S_DONE},
    [f_SetInteger] = {"fmi2SetInteger", S_INST | S_INIT | S_DONE},
    [f_SetBoolean] = {"fmi2SetBoolean", S_INST | S_INIT | S_DONE},
    [f_SetString] = {"fmi2SetString", S_INST | S_INIT | S_DONE},
    [f_GetFMUstate] = {"fmi2GetFMUstate", S_ALL},
    [f_SetFMUstate] = {"fmi2SetFMUstate", S_ALL},
    [f_FreeFMUstate] = {"fmi2FreeFMUstate", S_ALL},
    [f_SerializedSize] = {"fmi2SerializedFMUstateSize", S_ALL},
    [f_Serialize] = {"fmi2SerializeFMUstate", S_ALL},
    [f_DeSerialize] = {"fmi2DeSerializeFMUstate", S_ALL},
    [f_GetDirectionalDerivative] = {"fmi2GetDirectionalDerivative", 0},     /* providesDirectionalDerivative=false */
    [f_SetRealInputDerivatives] = {"fmi2SetRealInputDerivatives", 0},       /* canInterpolateInputs=false */
    [f_GetRealOutputDerivatives] = {"fmi2GetRealOutputDerivatives", 0},     /* maxOutputDerivativeOrder=0 */
    [f_DoStep] = {"fmi2DoStep", S_DONE},
    [f_CancelStep] = {"fmi2CancelStep", 0},                                 /* stepInProgress only */
    [f_GetStatus] = {"fmi2GetStatus", S_DONE | S_FAILED | S_TERM},
    [f_GetRealStatus] = {"fmi2GetRealStatus", S_DONE | S_FAILED | S_TERM},
    [f_GetIntegerStatus] = {"fmi2GetIntegerStatus", S_DONE | S_FAILED | S_TERM},
    [f_GetBooleanStatus] = {"fmi2GetBooleanStatus", S_DONE | S_FAILED | S_TERM},
    [f_GetStringStatus] = {"fmi2GetStringStatus", S_DONE | S_FAILED | S_TERM},
    [f_GetTypesPlatform] = {"fmi2GetTypesPlatform", S_ALL},
    [f_GetVersion] = {"fmi2GetVersion", S_ALL},
};

/* (function, state) pairs exercised, over all children (shared memory) */
static unsigned char *coverage;

typedef struct {
    int state;
    double time;
    int stop_defined;
    double stop;
} Model;

#define N_SLOTS 3
typedef struct {
    fmi2FMUstate p;
    Model m;           /* what restoring it gives (stop time excepted) */
} Slot;

static uint64_t rng;
static uint64_t next_rand(void)
{
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return rng;
}
static int pick(int n) { return (int)(next_rand() % (uint64_t)n); }
static double uniform(double a, double b) { return a + (b - a) * (double)(next_rand() >> 11) / 9007199254740992.0; }

static int state_index(int s)
{
    for (int i = 0; i < N_STATES; i++)
        if (s == 1 << i) return i;
    return 0;
}

/* The status set a call may answer: one status, or OK-or-Discard where the model decides. */
#define ONE(s) (1 << (s))
static int mismatch(const char *fn, const Model *m, int got, int allowed, long seq, int call)
{
    if (got >= 0 && got <= 5 && (allowed & ONE(got))) return 0;
    fprintf(stderr, "walk sequence %ld call %d: %s in state %s answered %s; expected", seq, call, fn,
            STATE_NAMES[state_index(m->state)], status_name(got));
    for (int s = 0; s <= 5; s++)
        if (allowed & ONE(s)) fprintf(stderr, " %s", status_name(s));
    fprintf(stderr, "\n");
    return 1;
}

/* One random call on c; the model m follows the expected answer. 0 if the FMU answered as the
 * standard says. */
static int random_call(fmi2Component c, Model *m, Slot *slots, unsigned char **ser, size_t *ser_size, long seq,
                       int call)
{
    fmi2ValueReference vr[256], vr2[256];
    double val[256];
    fmi2Boolean bval[256];
    int f = pick(N_FUNCTIONS + 8);                  /* fmi2DoStep 9 times as often as the others: */
    if (f >= N_FUNCTIONS) f = f_DoStep;             /* it leads on to stepFailed and terminated */
    int allowed_state = (TABLE[f].states & m->state) != 0;
    int want = ONE(fmi2Error), next = m->state, got;   /* default: refused, nothing changes */
    int invalid = pick(5) == 0;                       /* one call in five has an invalid argument */
    Model after = *m;
    coverage[f * N_STATES + state_index(m->state)] = 1;
    switch (f) {
    case f_GetTypesPlatform:
        return strcmp(F.GetTypesPlatform(), "default") != 0 && (fprintf(stderr, "fmi2GetTypesPlatform\n"), 1);
    case f_GetVersion:
        return strcmp(F.GetVersion(), "2.0") != 0 && (fprintf(stderr, "fmi2GetVersion\n"), 1);
    case f_SetDebugLogging:
        got = F.SetDebugLogging(c, (fmi2Boolean)pick(2), 0, NULL);
        if (allowed_state) want = ONE(fmi2OK);
        break;
    case f_SetupExperiment: {
        static const double starts[] = {0.0, 0.25, 1e9, -3.0};
        double start = starts[pick(4)], stop = start + (1 + pick(12)) * h0;
        int stop_defined = pick(2);
        if (invalid) {
            if (pick(2)) start = NAN;
            else stop_defined = 1, stop = start - 1.0;
        }
        got = F.SetupExperiment(c, (fmi2Boolean)pick(2), 1e-6, start, (fmi2Boolean)stop_defined, stop);
        if (allowed_state) {
            want = invalid ? ONE(fmi2Error) : ONE(fmi2OK);
            next = invalid ? S_ERROR : m->state;
            if (!invalid) after.time = start, after.stop_defined = stop_defined, after.stop = stop;
        }
        break;
    }
    case f_EnterInit:
        got = F.EnterInitializationMode(c);
        if (allowed_state) want = ONE(fmi2OK), next = S_INIT;
        break;
    case f_ExitInit:
        got = F.ExitInitializationMode(c);          /* parameters are only ever set to their start values */
        if (allowed_state) want = ONE(fmi2OK), next = S_DONE;
        break;
    case f_Terminate:
        got = F.Terminate(c);
        if (allowed_state) want = ONE(fmi2OK), next = S_TERM;
        break;
    case f_Reset:
        got = F.Reset(c);
        if (allowed_state) want = ONE(fmi2OK), next = S_INST, after.time = 0.0, after.stop_defined = 0;
        break;
    case f_GetReal: {
        int k = select_vars('R', 0, 0, vr), n = k ? 1 + pick(k) : 0, bad = invalid;
        for (int i = 0; i < n; i++) vr2[i] = vr[pick(k)];
        if (bad) {
            int nb = select_vars('B', 0, 0, vr);
            vr2[pick(n ? n : 1)] = nb && pick(2) ? vr[pick(nb)] : (fmi2ValueReference)(nvars + pick(1000));
            if (!n) n = 1;
        }
        for (int i = 0; i < n; i++) val[i] = NAN;
        got = F.GetReal(c, vr2, (size_t)n, val);
        if (allowed_state) {
            want = bad ? ONE(fmi2Error) : ONE(fmi2OK);
            next = bad ? S_ERROR : m->state;
            if (!bad && got == fmi2OK && m->state != S_ERROR)
                for (int i = 0; i < n; i++)
                    if (!isfinite(val[i])) {
                        fprintf(stderr, "walk sequence %ld call %d: fmi2GetReal vr %u = %g\n", seq, call,
                                (unsigned)vr2[i], val[i]);
                        return 1;
                    }
        }
        break;
    }
    case f_GetBoolean: {
        int k = select_vars('B', 0, 0, vr), n = 0, bad = 0;
        if (invalid) {                                 /* a Real variable, or none at all */
            int nr = select_vars('R', 0, 0, vr2);
            vr2[0] = nr && pick(2) ? vr2[pick(nr)] : (fmi2ValueReference)(nvars + pick(100));
            n = 1, bad = 1;
        } else if (k && pick(4)) {
            n = 1 + pick(k);
            for (int i = 0; i < n; i++) vr2[i] = vr[pick(k)];
        }
        got = F.GetBoolean(c, vr2, (size_t)n, bval);
        if (allowed_state) want = bad ? ONE(fmi2Error) : ONE(fmi2OK), next = bad ? S_ERROR : m->state;
        break;
    }
    case f_GetInteger:
    case f_GetString:
    case f_SetInteger:
    case f_SetString: {                             /* this FMU has no Integer or String variables */
        int n = pick(3) ? 1 : 0;
        fmi2Integer iv[2] = {0, 0};
        fmi2String sv[2] = {"", ""};
        vr2[0] = (fmi2ValueReference)pick(nvars + 3);
        if (f == f_GetInteger) got = F.GetInteger(c, vr2, (size_t)n, iv);
        else if (f == f_GetString) got = F.GetString(c, vr2, (size_t)n, sv);
        else if (f == f_SetInteger) got = F.SetInteger(c, vr2, (size_t)n, iv);
        else got = F.SetString(c, vr2, (size_t)n, sv);
        if (allowed_state) want = n ? ONE(fmi2Error) : ONE(fmi2OK), next = n ? S_ERROR : m->state;
        break;
    }
    case f_SetReal: {
        int kind = invalid ? 3 + pick(3) : pick(3), n = 0, bad = 0;
        if (kind == 0) {                               /* inputs, moderate values */
            int k = select_vars('R', 'i', 0, vr);
            n = k ? 1 + pick(k) : 0;
            for (int i = 0; i < n; i++) vr2[i] = vr[pick(k)], val[i] = uniform(-1.0, 1.0);
        } else if (kind == 1) {                        /* a parameter, to its start value */
            int k = select_vars('R', 'p', 0, vr);
            n = k ? 1 : 0;
            if (n) vr2[0] = vr[pick(k)], val[0] = vars[vr2[0]].start;
            /* FMI 2.0 table footnote: in stepComplete only inputs and tunable parameters */
            bad = n && m->state == S_DONE && vars[vr2[0]].variability != 't';
        } else if (kind == 2) {
            n = 0;                                     /* nothing: fine */
        } else if (kind == 3) {                        /* not finite */
            int k = select_vars('R', 'i', 0, vr);
            n = 1, bad = 1;
            vr2[0] = k ? vr[pick(k)] : 0, val[0] = pick(2) ? NAN : INFINITY;
            if (!k) vr2[0] = (fmi2ValueReference)nvars;
        } else if (kind == 4) {                        /* an output */
            int k = select_vars('R', 'o', 0, vr);
            n = 1, bad = 1, val[0] = 0.0;
            vr2[0] = k ? vr[pick(k)] : (fmi2ValueReference)nvars;
        } else {                                       /* no such variable */
            n = 1, bad = 1, val[0] = 0.0, vr2[0] = (fmi2ValueReference)(nvars + pick(100));
        }
        got = F.SetReal(c, vr2, (size_t)n, val);
        if (allowed_state) want = bad ? ONE(fmi2Error) : ONE(fmi2OK), next = bad ? S_ERROR : m->state;
        break;
    }
    case f_SetBoolean: {
        int k = select_vars('B', 0, 0, vr), n = pick(2) && k ? 1 : 0;
        if (n) vr2[0] = vr[pick(k)], bval[0] = fmi2False;
        int bad = n && (vars[vr2[0]].causality == 'o'
                        || (m->state == S_DONE && vars[vr2[0]].causality == 'p' && vars[vr2[0]].variability != 't'));
        got = F.SetBoolean(c, vr2, (size_t)n, bval);
        if (allowed_state) want = bad ? ONE(fmi2Error) : ONE(fmi2OK), next = bad ? S_ERROR : m->state;
        break;
    }
    case f_GetFMUstate: {
        Slot *s = &slots[pick(N_SLOTS)];
        if (invalid) {
            got = F.GetFMUstate(c, NULL);
            if (allowed_state) want = ONE(fmi2Error), next = S_ERROR;
            break;
        }
        got = F.GetFMUstate(c, &s->p);
        if (allowed_state) {
            want = ONE(fmi2OK);
            if (got == fmi2OK) s->m = *m;
        }
        break;
    }
    case f_SetFMUstate: {
        Slot *s = &slots[pick(N_SLOTS)];
        if (!s->p || invalid) {
            static unsigned char junk[200];
            memset(junk, pick(256), sizeof junk);
            got = F.SetFMUstate(c, pick(2) ? NULL : (fmi2FMUstate)junk);
            if (allowed_state) want = ONE(fmi2Error), next = S_ERROR;
            break;
        }
        got = F.SetFMUstate(c, s->p);
        if (allowed_state) {
            if (s->m.state == S_ERROR) want = ONE(fmi2Error), next = S_ERROR;   /* for debugging only */
            else {
                want = ONE(fmi2OK), next = s->m.state;
                after.time = s->m.time;
            }
        }
        break;
    }
    case f_FreeFMUstate: {
        Slot *s = &slots[pick(N_SLOTS)];
        got = F.FreeFMUstate(c, &s->p);
        if (allowed_state) {
            want = ONE(fmi2OK);
            if (got == fmi2OK && s->p) {
                fprintf(stderr, "walk sequence %ld call %d: fmi2FreeFMUstate left the pointer set\n", seq, call);
                return 1;
            }
        }
        break;
    }
    case f_SerializedSize:
    case f_Serialize: {
        Slot *s = &slots[pick(N_SLOTS)];
        size_t size = 0;
        if (!s->p) {
            got = f == f_Serialize ? F.SerializeFMUstate(c, NULL, NULL, 0) : F.SerializedFMUstateSize(c, NULL, &size);
            if (allowed_state) want = ONE(fmi2Error), next = S_ERROR;
            break;
        }
        got = F.SerializedFMUstateSize(c, s->p, &size);
        if (f == f_SerializedSize || got != fmi2OK) {
            if (allowed_state) want = ONE(fmi2OK);
            break;
        }
        free(*ser);
        *ser = malloc(size ? size : 1);
        *ser_size = size;
        size_t given = invalid ? size - 1 : size;
        got = F.SerializeFMUstate(c, s->p, (fmi2Byte *)*ser, given);
        if (allowed_state) want = invalid ? ONE(fmi2Error) : ONE(fmi2OK), next = invalid ? S_ERROR : m->state;
        if (got != fmi2OK) free(*ser), *ser = NULL;
        else slots[N_SLOTS].m = s->m;                  /* what the serialized state restores to */
        break;
    }
    case f_DeSerialize: {
        Slot *s = &slots[pick(N_SLOTS)];
        if (!*ser || invalid) {
            unsigned char junk[64] = {0};
            got = F.DeSerializeFMUstate(c, (const fmi2Byte *)(*ser ? *ser : junk), *ser ? *ser_size - 8 : 64, &s->p);
            if (allowed_state) want = ONE(fmi2Error), next = S_ERROR;
            break;
        }
        Model saved = slots[N_SLOTS].m;               /* kept by the host, not read from the blob */
        got = F.DeSerializeFMUstate(c, (const fmi2Byte *)*ser, *ser_size, &s->p);
        if (allowed_state) {
            want = ONE(fmi2OK);
            if (got == fmi2OK) s->m = saved;
        }
        break;
    }
    case f_GetDirectionalDerivative: {
        double dv = 1.0, du = 0.0;
        vr[0] = 0;
        got = F.GetDirectionalDerivative(c, vr, 1, vr, 1, &dv, &du);
        break;
    }
    case f_SetRealInputDerivatives: {
        fmi2Integer order = 1;
        vr[0] = 0, val[0] = 0.0;
        got = F.SetRealInputDerivatives(c, vr, 1, &order, val);
        break;
    }
    case f_GetRealOutputDerivatives: {
        fmi2Integer order = 1;
        vr[0] = 0;
        got = F.GetRealOutputDerivatives(c, vr, 1, &order, val);
        break;
    }
    case f_CancelStep:
        got = F.CancelStep(c);
        break;
    case f_DoStep: {
        double h = (1 + pick(3)) * h0, t = m->time;
        int kind = pick(6) == 0 ? 3 : invalid ? pick(3) : 4;
        if (kind == 0) h = pick(2) ? 0.0 : -h0;
        else if (kind == 1) h = NAN;
        else if (kind == 2) t = m->time + (pick(2) ? 0.5 * h : -0.5 * h - 1.0);    /* off the FMU's time */
        else if (kind == 3) h = 2e5;                                               /* longer than 1e5 s */
        got = F.DoStep(c, t, h, fmi2True);
        if (allowed_state) {
            if (kind <= 2) want = ONE(fmi2Error), next = S_ERROR;
            else if (m->stop_defined && t + h > m->stop + 0.5 * h0) want = ONE(fmi2Error), next = S_ERROR;
            else if (kind == 3) want = ONE(fmi2Discard), next = S_FAILED;
            else {
                want = ONE(fmi2OK) | ONE(fmi2Discard);      /* the model may not complete a step */
                next = got == fmi2Discard ? S_FAILED : S_DONE;
                if (got == fmi2OK) after.time = t + h;
            }
        }
        break;
    }
    case f_GetStatus: {
        fmi2Status v;
        int nul = invalid;
        got = F.GetStatus(c, pick(2) ? fmi2DoStepStatus : fmi2PendingStatus, nul ? NULL : &v);
        if (allowed_state) want = nul ? ONE(fmi2Error) : ONE(fmi2OK) | ONE(fmi2Discard), next = nul ? S_ERROR : m->state;
        break;
    }
    case f_GetRealStatus: {
        fmi2Real v = -1.0;
        int nul = invalid;
        got = F.GetRealStatus(c, fmi2LastSuccessfulTime, nul ? NULL : &v);
        if (allowed_state) {
            want = nul ? ONE(fmi2Error) : ONE(fmi2OK), next = nul ? S_ERROR : m->state;
            if (got == fmi2OK && v != m->time) {
                fprintf(stderr, "walk sequence %ld call %d: fmi2LastSuccessfulTime %.17g, the time is %.17g\n", seq,
                        call, v, m->time);
                return 1;
            }
        }
        break;
    }
    case f_GetIntegerStatus:
    case f_GetStringStatus: {                    /* no Integer or String status kinds exist */
        fmi2Integer iv;
        fmi2String sv;
        got = f == f_GetIntegerStatus ? F.GetIntegerStatus(c, fmi2DoStepStatus, &iv)
                                      : F.GetStringStatus(c, fmi2PendingStatus, &sv);
        if (allowed_state) want = ONE(fmi2Discard);    /* FMI 2.0 2.1.3: the status information is not there */
        break;
    }
    case f_GetBooleanStatus: {
        fmi2Boolean v;
        int nul = invalid;
        got = F.GetBooleanStatus(c, fmi2Terminated, nul ? NULL : &v);
        if (allowed_state) want = nul ? ONE(fmi2Error) : ONE(fmi2OK), next = nul ? S_ERROR : m->state;
        break;
    }
    default:
        return 0;
    }
    if (mismatch(TABLE[f].name, m, got, want, seq, call)) return 1;
    after.state = next;
    *m = after;
    return 0;
}

/* One sequence in a child: instantiate, 1..80 random calls, free everything; the exit code says
 * how it went (0 as the standard says, 1 a wrong status, 3 a leak). */
static int one_sequence(long seq, uint64_t seed)
{
    size_t base = ALLOCATED();
    rng = seed * 0x9E3779B97F4A7C15ull + 0x2545F4914F6CDD1Dull + (uint64_t)seq;
    if (!rng) rng = 1;
    for (int i = 0; i < 4; i++) next_rand();
    fmi2Component c = instantiate();
    if (!c) { fprintf(stderr, "walk sequence %ld: fmi2Instantiate failed\n", seq); return 1; }
    Model m = {S_INST, 0.0, 0, 0.0};
    Slot slots[N_SLOTS + 1];                   /* slots[N_SLOTS].m: the serialized state's model */
    memset(slots, 0, sizeof slots);
    unsigned char *ser = NULL;
    size_t ser_size = 0;
    int calls = 1 + pick(80), rc = 0;
    /* most sequences start by initializing, so that the later states are reached often */
    if (pick(4)) {
        F.SetupExperiment(c, fmi2False, 0.0, 0.0, fmi2False, 0.0);
        F.EnterInitializationMode(c);
        if (F.ExitInitializationMode(c) != fmi2OK) { fprintf(stderr, "walk sequence %ld: init failed\n", seq); return 1; }
        m.state = S_DONE;
    }
    for (int k = 0; k < calls && !rc; k++) rc = random_call(c, &m, slots, &ser, &ser_size, seq, k);
    for (int i = 0; i < N_SLOTS; i++)
        if (slots[i].p) F.FreeFMUstate(c, &slots[i].p);
    F.FreeInstance(c);
    free(ser);
    if (!rc && ALLOCATED() != base) {
        fprintf(stderr, "walk sequence %ld: %ld bytes still allocated after fmi2FreeInstance\n", seq,
                (long)(ALLOCATED() - base));
        return 3;
    }
    return rc;
}

static int walk(unsigned long seed, int sequences)
{
    coverage = mmap(NULL, N_FUNCTIONS * N_STATES, PROT_READ | PROT_WRITE, MAP_SHARED | MAP_ANONYMOUS, -1, 0);
    if (coverage == MAP_FAILED) return 2;
    memset(coverage, 0, N_FUNCTIONS * N_STATES);
    int bad = 0, crashed = 0, hung = 0, leaked = 0;
    for (long seq = 0; seq < sequences; seq++) {
        fflush(stderr);
        pid_t pid = fork();
        if (pid < 0) { perror("fork"); return 2; }
        if (pid == 0) {
            alarm(10);
            int rc = one_sequence(seq, seed);
            fflush(stderr);
            exit(rc);      /* exit, not _exit: the sanitizers' and valgrind's checks at exit run */
        }
        int status = 0;
        waitpid(pid, &status, 0);
        if (WIFSIGNALED(status)) {
            if (WTERMSIG(status) == SIGALRM) hung++;
            else crashed++;
            fprintf(stderr, "walk sequence %ld: ended by signal %d\n", seq, WTERMSIG(status));
        } else if (WEXITSTATUS(status) == 3) leaked++;
        else if (WEXITSTATUS(status) != 0) {
            bad++;
            if (WEXITSTATUS(status) != 1) fprintf(stderr, "walk sequence %ld: exit code %d\n", seq, WEXITSTATUS(status));
        }
    }
    int pairs = 0, table_pairs = 0;
    for (int f = 0; f < N_FUNCTIONS; f++)
        for (int s = 0; s < N_STATES; s++) {
            pairs += coverage[f * N_STATES + s];
            table_pairs += coverage[f * N_STATES + s] && (TABLE[f].states & (1 << s));
        }
    printf("walk: %d sequences, %d wrong statuses, %d crashes, %d hangs, %d leaks; %d (function, state) pairs "
           "exercised, %d of them allowed by the table\n", sequences, bad, crashed, hung, leaked, pairs, table_pairs);
    for (int f = 0; f < N_FUNCTIONS; f++)
        for (int s = 0; s < N_STATES; s++)
            if (coverage[f * N_STATES + s]) printf("pair %s %s\n", TABLE[f].name, STATE_NAMES[s]);
    return bad || crashed || hung || leaked ? 1 : 0;
}
