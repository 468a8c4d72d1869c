/*
 * firmware_sim.firmware._control: the C control ISR and reference (control.c) as CPython types with
 * the interface of firmware_sim/firmware/controller.py's Controller and Reference, which the rig
 * drives (firmware_sim/firmware/native.py is the Python face of this module), and the fixed-point
 * helpers of fw_fixed.h, for the tests that hold them to fixedpoint.py.
 *
 * Python integers cross into the firmware's words as the model defines: encoder counts wrap to
 * 32 bits (any int), setpoint fields and start positions saturate to int32 (any int); ticks must be
 * in [-2^62, 2^62), and state written directly must be int32 (else ValueError). A refused call
 * raises ValueError with the model's message and changes nothing.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <string.h>

#include "control.h"
#include "fw_fixed.h"

static struct fw_wire_scales wire_scales; /* from firmware_sim.firmware.constants, at import */

/* --- conversions ------------------------------------------------------------------------------------ */

/* Any int → its value saturated to int64, with *overflow set when it was beyond. */
static int as_int64(PyObject *o, int64_t *out, int *overflow)
{
    long long v = PyLong_AsLongLongAndOverflow(o, overflow);
    if (v == -1 && PyErr_Occurred()) {
        return -1;
    }
    *out = *overflow > 0 ? INT64_MAX : *overflow < 0 ? INT64_MIN : (int64_t)v;
    return 0;
}

/* Any int → int32, saturated (the model's sat32). */
static int as_sat32(PyObject *o, int32_t *out)
{
    int64_t v;
    int overflow;
    if (as_int64(o, &v, &overflow) < 0) {
        return -1;
    }
    *out = fw_sat32(v);
    return 0;
}

/* Any int → int32, wrapped modulo 2^32 (the model's wrap32). */
static int as_wrap32(PyObject *o, int32_t *out)
{
    unsigned long long v;
    if (!PyLong_Check(o)) {
        PyErr_Format(PyExc_TypeError, "expected an int, got %.100s", Py_TYPE(o)->tp_name);
        return -1;
    }
    v = PyLong_AsUnsignedLongLongMask(o); /* modulo 2^64 */
    if (v == (unsigned long long)-1 && PyErr_Occurred()) {
        return -1;
    }
    *out = fw_wrap32((int64_t)(uint32_t)v);
    return 0;
}

/* An int32 or ValueError naming `what`. */
static int as_int32(PyObject *o, int32_t *out, const char *what)
{
    int64_t v;
    int overflow;
    if (as_int64(o, &v, &overflow) < 0) {
        return -1;
    }
    if (overflow || v < INT32_MIN || v > INT32_MAX) {
        PyErr_Format(PyExc_ValueError, "%s: %R is outside int32", what, o);
        return -1;
    }
    *out = (int32_t)v;
    return 0;
}

/* A tick in [-2^62, 2^62) or ValueError. */
static int as_tick(PyObject *o, int64_t *out, const char *what)
{
    int overflow;
    if (as_int64(o, out, &overflow) < 0) {
        return -1;
    }
    if (overflow || *out < -FW_TICK_LIMIT || *out >= FW_TICK_LIMIT) {
        PyErr_Format(PyExc_ValueError, "%s %R is outside [-2^62, 2^62)", what, o);
        return -1;
    }
    return 0;
}

typedef int (*convert)(PyObject *, int32_t *);

static int convert_int32(PyObject *o, int32_t *out)
{
    return as_int32(o, out, "a firmware word");
}

/* Three ints from a sequence, each through `conv`. */
static int parse3(PyObject *seq, int32_t out[FW_JOINTS], convert conv, const char *what)
{
    PyObject *fast = PySequence_Fast(seq, what);
    Py_ssize_t j;
    if (fast == NULL) {
        return -1;
    }
    if (PySequence_Fast_GET_SIZE(fast) != FW_JOINTS) {
        PyErr_Format(PyExc_ValueError, "%s: expected %d values, got %zd", what, FW_JOINTS,
                     PySequence_Fast_GET_SIZE(fast));
        Py_DECREF(fast);
        return -1;
    }
    for (j = 0; j < FW_JOINTS; ++j) {
        if (conv(PySequence_Fast_GET_ITEM(fast, j), &out[j]) < 0) {
            Py_DECREF(fast);
            return -1;
        }
    }
    Py_DECREF(fast);
    return 0;
}

static PyObject *list3(const int32_t v[FW_JOINTS])
{
    return Py_BuildValue("[lll]", (long)v[0], (long)v[1], (long)v[2]);
}

static PyObject *setpoint_tuple(const struct fw_setpoint *sp)
{
    return Py_BuildValue("(L(lll)(lll)(lll))", (long long)sp->target_tick, (long)sp->position_q28[0],
                         (long)sp->position_q28[1], (long)sp->position_q28[2], (long)sp->velocity_q16[0],
                         (long)sp->velocity_q16[1], (long)sp->velocity_q16[2], (long)sp->torque_q28[0],
                         (long)sp->torque_q28[1], (long)sp->torque_q28[2]);
}

/* --- the constants ---------------------------------------------------------------------------------- */

#define FIELD(name) {#name, offsetof(struct fw_constants, name), 1}
#define FIELD3(name) {#name, offsetof(struct fw_constants, name), FW_JOINTS}

static const struct {
    const char *name;
    size_t offset;
    int count;
} constant_fields[] = {
    FIELD(rate_hz),
    FIELD(kp_q16),
    FIELD(kd_q16),
    FIELD(m1l1sq_q34),
    FIELD(ml1sq_q34),
    FIELD(m2l1l2_q34),
    FIELD(m2l2sq_q34),
    FIELD(rotor_q34),
    FIELD(g_shoulder_q28),
    FIELD(g_elbow_q28),
    FIELD(inv_2pi_q30),
    FIELD(rad_per_count_qn),
    FIELD(position_shift),
    FIELD(vel_per_count_q24),
    FIELD(vel_filter_shift),
    FIELD(current_per_adc_q24),
    FIELD(amp_per_nm_q16),
    FIELD(amp_per_nm_backdriven_q16),
    FIELD(gearbox_speed_q16),
    FIELD(ohm_q16),
    FIELD(volt_per_rad_s_q16),
    FIELD(inv_supply_q16),
    FIELD(max_duty_q15),
    FIELD(current_limit_q24),
    FIELD3(position_min_wire),
    FIELD3(position_max_wire),
    FIELD(position_tolerance_wire),
    FIELD(velocity_limit_wire),
    FIELD(hold_decel_q16_per_tick),
};

#define CONSTANT_FIELDS (sizeof constant_fields / sizeof constant_fields[0])

/* A FirmwareConstants (any object with its fields) into *k, unchecked. */
static int read_constants(PyObject *obj, struct fw_constants *k)
{
    size_t i;
    memset(k, 0, sizeof *k);
    for (i = 0; i < CONSTANT_FIELDS; ++i) {
        int32_t *dst = (int32_t *)((char *)k + constant_fields[i].offset);
        PyObject *value = PyObject_GetAttrString(obj, constant_fields[i].name);
        int ok;
        if (value == NULL) {
            return -1;
        }
        if (constant_fields[i].count == 1) {
            ok = as_int32(value, dst, constant_fields[i].name);
        } else {
            ok = parse3(value, dst, convert_int32, constant_fields[i].name);
        }
        Py_DECREF(value);
        if (ok < 0) {
            return -1;
        }
    }
    k->wire = wire_scales;
    return 0;
}

/* read_constants, then fw_constants_check: ValueError naming the range broken. */
static int checked_constants(PyObject *obj, struct fw_constants *k)
{
    enum fw_constants_error e;
    if (read_constants(obj, k) < 0) {
        return -1;
    }
    e = fw_constants_check(k);
    if (e != FW_CONSTANTS_OK) {
        PyErr_Format(PyExc_ValueError, "constants the C firmware cannot run: %s", fw_constants_error_text(e));
        return -1;
    }
    return 0;
}

/* --- Reference -------------------------------------------------------------------------------------- */

typedef struct {
    PyObject_HEAD
    PyObject *k_obj;
    struct fw_constants k;
    struct fw_reference r;
} ReferenceObject;

static PyTypeObject ReferenceType;

static int Reference_init(ReferenceObject *self, PyObject *args, PyObject *kwds)
{
    static char *names[] = {"k", NULL};
    PyObject *k;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "O:Reference", names, &k)) {
        return -1;
    }
    if (checked_constants(k, &self->k) < 0) {
        return -1;
    }
    Py_INCREF(k);
    Py_XSETREF(self->k_obj, k);
    fw_reference_init(&self->r, &self->k);
    return 0;
}

static void Reference_dealloc(ReferenceObject *self)
{
    Py_XDECREF(self->k_obj);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *raise_status(enum fw_status s, const struct fw_reference *r, int64_t tick)
{
    switch (s) {
    case FW_QUEUE_FULL:
        PyErr_Format(PyExc_ValueError, "the reference's setpoint queue is full (%d setpoints)", FW_QUEUE_CAPACITY);
        break;
    case FW_TICK_BACKWARDS:
        PyErr_Format(PyExc_ValueError, "tick %lld is before tick %lld, the last the reference was updated to",
                     (long long)tick, (long long)r->tick);
        break;
    case FW_TICK_RANGE:
        PyErr_Format(PyExc_ValueError, "tick %lld is outside [-2^62, 2^62)", (long long)tick);
        break;
    case FW_OK:
        Py_RETURN_NONE;
    }
    return NULL;
}

/* update's tick: any int; one beyond int64 is refused as out of range, like one beyond 2^62. */
static int update_tick(PyObject *o, const struct fw_reference *r, int64_t *tick)
{
    int overflow;
    if (as_int64(o, tick, &overflow) < 0) {
        return -1;
    }
    if (overflow < 0 || *tick < r->tick) {
        if (overflow < 0) {
            PyErr_Format(PyExc_ValueError, "tick %R is before tick %lld, the last the reference was updated to",
                         o, (long long)r->tick);
        } else {
            raise_status(FW_TICK_BACKWARDS, r, *tick);
        }
        return -1;
    }
    if (overflow > 0 || *tick >= FW_TICK_LIMIT) {
        PyErr_Format(PyExc_ValueError, "tick %R is outside [-2^62, 2^62)", o);
        return -1;
    }
    return 0;
}

static PyObject *Reference_update(ReferenceObject *self, PyObject *arg)
{
    int64_t tick;
    if (update_tick(arg, &self->r, &tick) < 0) {
        return NULL;
    }
    return raise_status(fw_reference_update(&self->r, tick), &self->r, tick);
}

static PyObject *Reference_start_at(ReferenceObject *self, PyObject *arg)
{
    int32_t position[FW_JOINTS];
    if (parse3(arg, position, as_sat32, "position_q28") < 0) {
        return NULL;
    }
    fw_reference_start_at(&self->r, position);
    Py_RETURN_NONE;
}

/* A FixedSetpoint tuple into *sp: fields saturated to int32, the target tick any int (checked by push). */
static int parse_setpoint(PyObject *obj, struct fw_setpoint *sp, PyObject **target)
{
    PyObject *fast = PySequence_Fast(obj, "a setpoint (target tick, positions, velocities, torques)");
    int overflow, ok = -1;
    if (fast == NULL) {
        return -1;
    }
    if (PySequence_Fast_GET_SIZE(fast) != 4) {
        PyErr_SetString(PyExc_ValueError, "a setpoint is (target tick, positions, velocities, torques)");
    } else if (as_int64(PySequence_Fast_GET_ITEM(fast, 0), &sp->target_tick, &overflow) == 0 &&
               parse3(PySequence_Fast_GET_ITEM(fast, 1), sp->position_q28, as_sat32, "positions") == 0 &&
               parse3(PySequence_Fast_GET_ITEM(fast, 2), sp->velocity_q16, as_sat32, "velocities") == 0 &&
               parse3(PySequence_Fast_GET_ITEM(fast, 3), sp->torque_q28, as_sat32, "torques") == 0) {
        *target = PySequence_Fast_GET_ITEM(fast, 0);
        Py_INCREF(*target);
        ok = 0;
    }
    Py_DECREF(fast);
    return ok;
}

static PyObject *Reference_push(ReferenceObject *self, PyObject *arg)
{
    struct fw_setpoint sp;
    PyObject *target;
    enum fw_status s;
    if (parse_setpoint(arg, &sp, &target) < 0) {
        return NULL;
    }
    s = fw_reference_push(&self->r, &sp);
    if (s == FW_TICK_RANGE) {
        PyErr_Format(PyExc_ValueError, "target tick %R is outside [-2^62, 2^62)", target);
        Py_DECREF(target);
        return NULL;
    }
    Py_DECREF(target);
    return raise_status(s, &self->r, 0);
}

static PyObject *Reference_hold(ReferenceObject *self, PyObject *unused)
{
    (void)unused;
    fw_reference_hold(&self->r);
    Py_RETURN_NONE;
}

static PyObject *Reference_due(ReferenceObject *self, PyObject *arg)
{
    int64_t tick;
    int overflow;
    if (as_int64(arg, &tick, &overflow) < 0) {
        return NULL;
    }
    return PyLong_FromUnsignedLong(fw_reference_due(&self->r, tick));
}

static PyObject *Reference_get_queue(ReferenceObject *self, void *closure)
{
    PyObject *out = PyTuple_New((Py_ssize_t)self->r.count);
    uint32_t i;
    (void)closure;
    if (out == NULL) {
        return NULL;
    }
    for (i = 0; i < self->r.count; ++i) {
        PyObject *sp = setpoint_tuple(fw_reference_queued(&self->r, i));
        if (sp == NULL) {
            Py_DECREF(out);
            return NULL;
        }
        PyTuple_SET_ITEM(out, (Py_ssize_t)i, sp);
    }
    return out;
}

static PyObject *Reference_get_previous(ReferenceObject *self, void *closure)
{
    (void)closure;
    if (!self->r.has_previous) {
        Py_RETURN_NONE;
    }
    return setpoint_tuple(&self->r.previous);
}

static PyObject *Reference_get_queued(ReferenceObject *self, void *closure)
{
    (void)closure;
    return PyLong_FromUnsignedLong(self->r.count);
}

static PyObject *Reference_get_holding(ReferenceObject *self, void *closure)
{
    (void)closure;
    return PyBool_FromLong(self->r.holding);
}

static PyObject *Reference_get_tick(ReferenceObject *self, void *closure)
{
    (void)closure;
    return PyLong_FromLongLong(self->r.tick);
}

static PyObject *Reference_get_k(ReferenceObject *self, void *closure)
{
    (void)closure;
    if (self->k_obj == NULL) {
        Py_RETURN_NONE;
    }
    Py_INCREF(self->k_obj);
    return self->k_obj;
}

/* The reference's vectors, by offset into struct fw_reference; settable with int32 values. */
#define REF_VECTOR(field) ((void *)offsetof(struct fw_reference, field))

static PyObject *Reference_get_vector(ReferenceObject *self, void *closure)
{
    return list3((const int32_t *)((const char *)&self->r + (size_t)closure));
}

static int Reference_set_vector(ReferenceObject *self, PyObject *value, void *closure)
{
    int32_t v[FW_JOINTS];
    if (value == NULL) {
        PyErr_SetString(PyExc_AttributeError, "cannot delete a reference vector");
        return -1;
    }
    if (parse3(value, v, convert_int32, "a reference vector") < 0) {
        return -1;
    }
    memcpy((char *)&self->r + (size_t)closure, v, sizeof v);
    return 0;
}

/* The struct itself, for the C device (device.h) that drives it: a capsule named
 * "firmware_sim.fw_reference", valid while this object lives (the device keeps a reference to it). */
static PyObject *Reference_get_capsule(ReferenceObject *self, void *closure)
{
    (void)closure;
    return PyCapsule_New(&self->r, "firmware_sim.fw_reference", NULL);
}

static PyMethodDef Reference_methods[] = {
    {"start_at", (PyCFunction)Reference_start_at, METH_O, "Hold still at position_q28 (saturated to int32)."},
    {"push", (PyCFunction)Reference_push, METH_O, "Queue a FixedSetpoint (fields saturated to int32)."},
    {"hold", (PyCFunction)Reference_hold, METH_NOARGS, "Stop following setpoints: decelerate to rest and hold."},
    {"update", (PyCFunction)Reference_update, METH_O, "The reference of a tick."},
    {"due", (PyCFunction)Reference_due, METH_O, "How many queued setpoints update(tick) would take."},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef Reference_getset[] = {
    {"queue", (getter)Reference_get_queue, NULL, "the queued setpoints, oldest first", NULL},
    {"previous", (getter)Reference_get_previous, NULL, "the setpoint interpolated from, or None", NULL},
    {"queued", (getter)Reference_get_queued, NULL, "how many setpoints are queued", NULL},
    {"holding", (getter)Reference_get_holding, NULL, "decelerating to rest and holding", NULL},
    {"tick", (getter)Reference_get_tick, NULL, "the last tick updated to", NULL},
    {"k", (getter)Reference_get_k, NULL, "the FirmwareConstants", NULL},
    {"_capsule", (getter)Reference_get_capsule, NULL, "the struct fw_reference, for the C device", NULL},
    {"position", (getter)Reference_get_vector, (setter)Reference_set_vector, "Q28 rad", REF_VECTOR(position_q28)},
    {"velocity", (getter)Reference_get_vector, (setter)Reference_set_vector, "Q16 rad/s", REF_VECTOR(velocity_q16)},
    {"acceleration", (getter)Reference_get_vector, (setter)Reference_set_vector, "Q16 rad/s^2",
     REF_VECTOR(acceleration_q16)},
    {"torque", (getter)Reference_get_vector, (setter)Reference_set_vector, "Q28 N m", REF_VECTOR(torque_q28)},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject ReferenceType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "firmware_sim.firmware._control.Reference",
    .tp_basicsize = sizeof(ReferenceObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "controller.Reference in C (control.c).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Reference_init,
    .tp_dealloc = (destructor)Reference_dealloc,
    .tp_methods = Reference_methods,
    .tp_getset = Reference_getset,
};

/* --- Controller ------------------------------------------------------------------------------------- */

typedef struct {
    PyObject_HEAD
    PyObject *k_obj;
    struct fw_constants k;
    struct fw_controller c;
} ControllerObject;

static int Controller_init(ControllerObject *self, PyObject *args, PyObject *kwds)
{
    static char *names[] = {"k", NULL};
    PyObject *k;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "O:Controller", names, &k)) {
        return -1;
    }
    if (checked_constants(k, &self->k) < 0) {
        return -1;
    }
    Py_INCREF(k);
    Py_XSETREF(self->k_obj, k);
    fw_controller_init(&self->c, &self->k);
    return 0;
}

static void Controller_dealloc(ControllerObject *self)
{
    Py_XDECREF(self->k_obj);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *Controller_prime(ControllerObject *self, PyObject *arg)
{
    int32_t counts[FW_JOINTS];
    if (parse3(arg, counts, as_wrap32, "counts") < 0) {
        return NULL;
    }
    fw_controller_prime(&self->c, counts);
    Py_RETURN_NONE;
}

static PyObject *Controller_sense(ControllerObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    int32_t counts[FW_JOINTS], acceleration[FW_JOINTS];
    const int32_t *a = NULL;
    if (nargs < 1 || nargs > 2) {
        PyErr_SetString(PyExc_TypeError, "sense(counts, acceleration=None)");
        return NULL;
    }
    if (parse3(args[0], counts, as_wrap32, "counts") < 0) {
        return NULL;
    }
    if (nargs == 2 && args[1] != Py_None) {
        if (parse3(args[1], acceleration, convert_int32, "acceleration") < 0) {
            return NULL;
        }
        a = acceleration;
    }
    fw_controller_sense(&self->c, counts, a);
    Py_RETURN_NONE;
}

static PyObject *Controller_computed_torque(ControllerObject *self, PyObject *arg)
{
    if (!PyObject_TypeCheck(arg, &ReferenceType)) {
        PyErr_SetString(PyExc_TypeError, "computed_torque takes a firmware_sim.firmware._control.Reference");
        return NULL;
    }
    fw_controller_computed_torque(&self->c, &((ReferenceObject *)arg)->r);
    return list3(self->c.torque_q28);
}

static PyObject *Controller_drive(ControllerObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    int32_t tau[FW_JOINTS], motion[FW_JOINTS];
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "drive(tau, motion)");
        return NULL;
    }
    if (parse3(args[0], tau, convert_int32, "tau") < 0 || parse3(args[1], motion, convert_int32, "motion") < 0) {
        return NULL;
    }
    fw_controller_drive(&self->c, tau, motion);
    return list3(self->c.duty_q15);
}

static PyObject *Controller_isr(ControllerObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    int32_t counts[FW_JOINTS];
    struct fw_reference *r = NULL;
    int64_t tick = 0;
    enum fw_status s;
    if (nargs != 3) {
        PyErr_SetString(PyExc_TypeError, "isr(counts, ref, tick)");
        return NULL;
    }
    if (parse3(args[0], counts, as_wrap32, "counts") < 0) {
        return NULL;
    }
    if (args[1] != Py_None) {
        if (!PyObject_TypeCheck(args[1], &ReferenceType)) {
            PyErr_SetString(PyExc_TypeError, "isr takes a firmware_sim.firmware._control.Reference or None");
            return NULL;
        }
        r = &((ReferenceObject *)args[1])->r;
        if (update_tick(args[2], r, &tick) < 0) {
            return NULL;
        }
    }
    s = fw_controller_isr(&self->c, counts, r, tick);
    if (s != FW_OK) {
        return raise_status(s, r, tick);
    }
    return list3(self->c.duty_q15);
}

#define CTL_VECTOR(field) ((void *)offsetof(struct fw_controller, field))

static PyObject *Controller_get_vector(ControllerObject *self, void *closure)
{
    return list3((const int32_t *)((const char *)&self->c + (size_t)closure));
}

static int Controller_set_vector(ControllerObject *self, PyObject *value, void *closure)
{
    int32_t v[FW_JOINTS];
    if (value == NULL) {
        PyErr_SetString(PyExc_AttributeError, "cannot delete a controller vector");
        return -1;
    }
    if (parse3(value, v, convert_int32, "a controller vector") < 0) {
        return -1;
    }
    memcpy((char *)&self->c + (size_t)closure, v, sizeof v);
    return 0;
}

static PyObject *Controller_get_saturated(ControllerObject *self, void *closure)
{
    (void)closure;
    return PyLong_FromUnsignedLong(self->c.saturated);
}

static PyObject *Controller_get_k(ControllerObject *self, void *closure)
{
    (void)closure;
    if (self->k_obj == NULL) {
        Py_RETURN_NONE;
    }
    Py_INCREF(self->k_obj);
    return self->k_obj;
}

/* The struct, for the C device: a capsule named "firmware_sim.fw_controller" (see Reference's). */
static PyObject *Controller_get_capsule(ControllerObject *self, void *closure)
{
    (void)closure;
    return PyCapsule_New(&self->c, "firmware_sim.fw_controller", NULL);
}

static PyMethodDef Controller_methods[] = {
    {"prime", (PyCFunction)Controller_prime, METH_O, "Take the first encoder reading without a velocity step."},
    {"sense", (PyCFunction)(void (*)(void))Controller_sense, METH_FASTCALL, "sense(counts, acceleration=None)"},
    {"computed_torque", (PyCFunction)Controller_computed_torque, METH_O, "tau (Q28 N m) for the reference."},
    {"drive", (PyCFunction)(void (*)(void))Controller_drive, METH_FASTCALL, "drive(tau, motion) -> duties"},
    {"isr", (PyCFunction)(void (*)(void))Controller_isr, METH_FASTCALL, "isr(counts, ref, tick) -> duties"},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef Controller_getset[] = {
    {"counts", (getter)Controller_get_vector, (setter)Controller_set_vector, "encoder counts", CTL_VECTOR(counts)},
    {"position", (getter)Controller_get_vector, (setter)Controller_set_vector, "Q28 rad", CTL_VECTOR(position_q28)},
    {"velocity", (getter)Controller_get_vector, (setter)Controller_set_vector, "Q16 rad/s", CTL_VECTOR(velocity_q16)},
    {"velocity_q24", (getter)Controller_get_vector, (setter)Controller_set_vector, "the filter's state, Q24",
     CTL_VECTOR(velocity_q24)},
    {"torque", (getter)Controller_get_vector, (setter)Controller_set_vector, "Q28 N m", CTL_VECTOR(torque_q28)},
    {"current", (getter)Controller_get_vector, (setter)Controller_set_vector, "Q24 A", CTL_VECTOR(current_q24)},
    {"duty", (getter)Controller_get_vector, (setter)Controller_set_vector, "Q15", CTL_VECTOR(duty_q15)},
    {"saturated", (getter)Controller_get_saturated, NULL, "bit j: joint j hit a limit this tick", NULL},
    {"k", (getter)Controller_get_k, NULL, "the FirmwareConstants", NULL},
    {"_capsule", (getter)Controller_get_capsule, NULL, "the struct fw_controller, for the C device", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject ControllerType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "firmware_sim.firmware._control.Controller",
    .tp_basicsize = sizeof(ControllerObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "controller.Controller in C (control.c).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Controller_init,
    .tp_dealloc = (destructor)Controller_dealloc,
    .tp_methods = Controller_methods,
    .tp_getset = Controller_getset,
};

/* --- module functions ------------------------------------------------------------------------------- */

static PyObject *py_from_wire(PyObject *mod, PyObject *const *args, Py_ssize_t nargs)
{
    int32_t p[FW_JOINTS], v[FW_JOINTS], f[FW_JOINTS];
    (void)mod;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "from_wire(target_tick, position_urad, velocity_mrad_s, torque_1e5)");
        return NULL;
    }
    if (parse3(args[1], p, convert_int32, "position_urad") < 0 ||
        parse3(args[2], v, convert_int32, "velocity_mrad_s") < 0 ||
        parse3(args[3], f, convert_int32, "torque_1e5") < 0) {
        return NULL;
    }
    return Py_BuildValue(
        "(O(LLL)(LLL)(LLL))", args[0], (long long)fw_wire_to_q(p[0], 28, wire_scales.angle_per_rad),
        (long long)fw_wire_to_q(p[1], 28, wire_scales.angle_per_rad),
        (long long)fw_wire_to_q(p[2], 28, wire_scales.angle_per_rad),
        (long long)fw_wire_to_q(v[0], 16, wire_scales.velocity_per_rad_s),
        (long long)fw_wire_to_q(v[1], 16, wire_scales.velocity_per_rad_s),
        (long long)fw_wire_to_q(v[2], 16, wire_scales.velocity_per_rad_s),
        (long long)fw_wire_to_q(f[0], 28, wire_scales.torque_per_nm),
        (long long)fw_wire_to_q(f[1], 28, wire_scales.torque_per_nm),
        (long long)fw_wire_to_q(f[2], 28, wire_scales.torque_per_nm));
}

static PyObject *py_setpoint_from_wire(PyObject *mod, PyObject *const *args, Py_ssize_t nargs)
{
    int32_t p[FW_JOINTS], v[FW_JOINTS], f[FW_JOINTS];
    int64_t tick;
    struct fw_setpoint sp;
    (void)mod;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "setpoint_from_wire(target_tick, position_urad, velocity_mrad_s, torque_1e5)");
        return NULL;
    }
    if (as_tick(args[0], &tick, "target tick") < 0 || parse3(args[1], p, convert_int32, "position_urad") < 0 ||
        parse3(args[2], v, convert_int32, "velocity_mrad_s") < 0 ||
        parse3(args[3], f, convert_int32, "torque_1e5") < 0) {
        return NULL;
    }
    fw_setpoint_from_wire(&wire_scales, tick, p, v, f, &sp);
    return setpoint_tuple(&sp);
}

static PyObject *py_check(PyObject *mod, PyObject *arg)
{
    struct fw_constants k;
    enum fw_constants_error e;
    (void)mod;
    if (read_constants(arg, &k) < 0) {
        return NULL;
    }
    e = fw_constants_check(&k);
    if (e == FW_CONSTANTS_OK) {
        Py_RETURN_NONE;
    }
    return PyUnicode_FromString(fw_constants_error_text(e));
}

/* The helpers, each refusing (ValueError) arguments outside the domain fw_fixed.h states. */

static int args_int64(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t want, int64_t *out, const char *sig)
{
    Py_ssize_t i;
    if (nargs != want) {
        PyErr_Format(PyExc_TypeError, "%s", sig);
        return -1;
    }
    for (i = 0; i < want; ++i) {
        int overflow;
        if (as_int64(args[i], &out[i], &overflow) < 0) {
            return -1;
        }
        if (overflow) {
            PyErr_Format(PyExc_ValueError, "%s: %R is outside int64", sig, args[i]);
            return -1;
        }
    }
    return 0;
}

static uint64_t magnitude(int64_t x)
{
    return x < 0 ? (uint64_t)0 - (uint64_t)x : (uint64_t)x;
}

static PyObject *py_wrap32(PyObject *mod, PyObject *arg)
{
    int32_t v;
    (void)mod;
    if (as_wrap32(arg, &v) < 0) {
        return NULL;
    }
    return PyLong_FromLong(v);
}

static PyObject *py_sat32(PyObject *mod, PyObject *arg)
{
    int32_t v;
    (void)mod;
    if (as_sat32(arg, &v) < 0) {
        return NULL;
    }
    return PyLong_FromLong(v);
}

static PyObject *py_sat16(PyObject *mod, PyObject *arg)
{
    int64_t v;
    int overflow;
    (void)mod;
    if (as_int64(arg, &v, &overflow) < 0) {
        return NULL;
    }
    return PyLong_FromLong(fw_sat16(v));
}

static PyObject *py_asr(PyObject *mod, PyObject *const *args, Py_ssize_t nargs)
{
    int64_t a[2];
    (void)mod;
    if (args_int64(args, nargs, 2, a, "asr(x, shift)") < 0) {
        return NULL;
    }
    if (a[1] < 0 || a[1] > 63) {
        PyErr_SetString(PyExc_ValueError, "asr: shift must be 0..63");
        return NULL;
    }
    return PyLong_FromLongLong(fw_asr64(a[0], (unsigned)a[1]));
}

static PyObject *py_mul(PyObject *mod, PyObject *const *args, Py_ssize_t nargs)
{
    int64_t a[3];
    (void)mod;
    if (args_int64(args, nargs, 3, a, "mul(a, b, shift)") < 0) {
        return NULL;
    }
    if (a[2] < 0 || a[2] > 63) {
        PyErr_SetString(PyExc_ValueError, "mul: shift must be 0..63");
        return NULL;
    }
    if (a[1] != 0 && magnitude(a[0]) > (uint64_t)INT64_MAX / magnitude(a[1])) {
        PyErr_SetString(PyExc_ValueError, "mul: |a*b| must be below 2^63");
        return NULL;
    }
    return PyLong_FromLong(fw_mul(a[0], a[1], (unsigned)a[2]));
}

static PyObject *py_div(PyObject *mod, PyObject *const *args, Py_ssize_t nargs)
{
    int64_t a[2];
    (void)mod;
    if (args_int64(args, nargs, 2, a, "div(a, b)") < 0) {
        return NULL;
    }
    return PyLong_FromLongLong(fw_div(a[0], a[1]));
}

static PyObject *py_muldiv(PyObject *mod, PyObject *const *args, Py_ssize_t nargs)
{
    int64_t a[3];
    (void)mod;
    if (args_int64(args, nargs, 3, a, "muldiv(a, b, c)") < 0) {
        return NULL;
    }
    if (!(a[0] > -(INT64_C(1) << 32) && a[0] < (INT64_C(1) << 32) && a[1] >= 0 && a[1] < a[2])) {
        PyErr_SetString(PyExc_ValueError, "muldiv: needs |a| < 2^32 and 0 <= b < c");
        return NULL;
    }
    return PyLong_FromLongLong(fw_muldiv(a[0], a[1], a[2]));
}

static PyObject *py_angle_to_turn(PyObject *mod, PyObject *const *args, Py_ssize_t nargs)
{
    int32_t angle, inv;
    (void)mod;
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "angle_to_turn(angle_q28, inv_2pi_q30)");
        return NULL;
    }
    if (as_int32(args[0], &angle, "angle_q28") < 0 || as_int32(args[1], &inv, "inv_2pi_q30") < 0) {
        return NULL;
    }
    return PyLong_FromUnsignedLong(fw_angle_to_turn(angle, inv));
}

static int as_turn(PyObject *o, uint32_t *out)
{
    int64_t v;
    int overflow;
    if (as_int64(o, &v, &overflow) < 0) {
        return -1;
    }
    if (overflow || v < 0 || v > (int64_t)UINT32_MAX) {
        PyErr_Format(PyExc_ValueError, "a turn must be 0..2^32-1, not %R", o);
        return -1;
    }
    *out = (uint32_t)v;
    return 0;
}

static PyObject *py_sin_q30(PyObject *mod, PyObject *arg)
{
    uint32_t turn;
    (void)mod;
    if (as_turn(arg, &turn) < 0) {
        return NULL;
    }
    return PyLong_FromLong(fw_sin_q30(turn));
}

static PyObject *py_cos_q30(PyObject *mod, PyObject *arg)
{
    uint32_t turn;
    (void)mod;
    if (as_turn(arg, &turn) < 0) {
        return NULL;
    }
    return PyLong_FromLong(fw_cos_q30(turn));
}

static PyMethodDef module_methods[] = {
    {"from_wire", (PyCFunction)(void (*)(void))py_from_wire, METH_FASTCALL,
     "controller.from_wire: a setpoint's wire counts in firmware units, exact (int32 counts)."},
    {"setpoint_from_wire", (PyCFunction)(void (*)(void))py_setpoint_from_wire, METH_FASTCALL,
     "fw_setpoint_from_wire: from_wire saturated to int32, as Reference.push takes it."},
    {"check", (PyCFunction)py_check, METH_O,
     "fw_constants_check: None, or the range of the C firmware a FirmwareConstants breaks."},
    {"wrap32", (PyCFunction)py_wrap32, METH_O, "fw_wrap32 (of any int, modulo 2^32)."},
    {"sat32", (PyCFunction)py_sat32, METH_O, "fw_sat32 (of any int)."},
    {"sat16", (PyCFunction)py_sat16, METH_O, "fw_sat16 (of any int)."},
    {"asr", (PyCFunction)(void (*)(void))py_asr, METH_FASTCALL, "fw_asr64(x, shift)."},
    {"mul", (PyCFunction)(void (*)(void))py_mul, METH_FASTCALL, "fw_mul(a, b, shift), |a*b| < 2^63."},
    {"div", (PyCFunction)(void (*)(void))py_div, METH_FASTCALL, "fw_div(a, b) of int64."},
    {"muldiv", (PyCFunction)(void (*)(void))py_muldiv, METH_FASTCALL, "fw_muldiv(a, b, c)."},
    {"angle_to_turn", (PyCFunction)(void (*)(void))py_angle_to_turn, METH_FASTCALL, "fw_angle_to_turn."},
    {"sin_q30", (PyCFunction)py_sin_q30, METH_O, "fw_sin_q30 of a Q32 turn."},
    {"cos_q30", (PyCFunction)py_cos_q30, METH_O, "fw_cos_q30 of a Q32 turn."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {
    PyModuleDef_HEAD_INIT,
    .m_name = "firmware_sim.firmware._control",
    .m_doc = "The C firmware's control ISR and reference (control.c); see firmware_sim.firmware.native.",
    .m_size = -1,
    .m_methods = module_methods,
};

static int read_scale(PyObject *constants, const char *name, int32_t *out)
{
    PyObject *v = PyObject_GetAttrString(constants, name);
    int ok;
    if (v == NULL) {
        return -1;
    }
    ok = as_int32(v, out, name);
    Py_DECREF(v);
    if (ok == 0 && *out < 1) {
        PyErr_Format(PyExc_ValueError, "%s must be at least 1", name);
        return -1;
    }
    return ok;
}

PyMODINIT_FUNC PyInit__control(void)
{
    PyObject *m, *constants;

    constants = PyImport_ImportModule("firmware_sim.firmware.constants");
    if (constants == NULL) {
        return NULL;
    }
    if (read_scale(constants, "WIRE_ANGLE_PER_RAD", &wire_scales.angle_per_rad) < 0 ||
        read_scale(constants, "WIRE_VELOCITY_PER_RAD_S", &wire_scales.velocity_per_rad_s) < 0 ||
        read_scale(constants, "WIRE_TORQUE_PER_NM", &wire_scales.torque_per_nm) < 0) {
        Py_DECREF(constants);
        return NULL;
    }
    Py_DECREF(constants);
    if (PyType_Ready(&ReferenceType) < 0 || PyType_Ready(&ControllerType) < 0) {
        return NULL;
    }
    m = PyModule_Create(&module_def);
    if (m == NULL) {
        return NULL;
    }
    Py_INCREF(&ReferenceType);
    Py_INCREF(&ControllerType);
    if (PyModule_AddObject(m, "Reference", (PyObject *)&ReferenceType) < 0 ||
        PyModule_AddObject(m, "Controller", (PyObject *)&ControllerType) < 0 ||
        PyModule_AddIntConstant(m, "QUEUE_CAPACITY", FW_QUEUE_CAPACITY) < 0 ||
        PyModule_AddObject(m, "TICK_LIMIT", PyLong_FromLongLong(FW_TICK_LIMIT)) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
