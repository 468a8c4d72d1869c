/*
 * CPython binding of the C protocol (protocol.h): firmware_sim.firmware._protocol. Thin: every call
 * answers the C status as an int (the wrapper, firmware_sim/firmware/native_protocol.py, turns it
 * into the reference's errors), buffers in and bytes out. The only file of the firmware that may use
 * Python.h and the heap.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <string.h>

#include "device.h"
#include "protocol.h"

/* --- the status names, from the C identifiers themselves --------------------------------------- */

#define STATUS(name) {#name, PROTO_##name}
static const struct {
    const char *name;
    int value;
} STATUSES[] = {
    STATUS(OK), STATUS(COBS_ZERO), STATUS(COBS_OVERRUN), STATUS(FRAME_TOO_LONG), STATUS(FRAME_TOO_SHORT),
    STATUS(CRC_MISMATCH), STATUS(FRAME_OVERFLOW), STATUS(PAYLOAD_TOO_LONG), STATUS(NO_ROOM),
    STATUS(UNKNOWN_ID), STATUS(BAD_LENGTH), STATUS(BAD_ENUM), STATUS(BAD_FLAGS), STATUS(OUT_OF_RANGE),
    STATUS(NO_VALUE), STATUS(BAD_JOINTS), STATUS(CAN_BAD_NODE), STATUS(CAN_JOINT_LENGTH),
    STATUS(CAN_UNKNOWN_TYPE), STATUS(CAN_LATCH_LENGTH), STATUS(CAN_LATCH_MISMATCH), STATUS(CAN_SEGMENT_LENGTH),
    STATUS(CAN_ABANDONED), STATUS(CAN_OUT_OF_ORDER), STATUS(CAN_SHORT_SEGMENT), STATUS(CAN_SEGMENT_SIZE),
    STATUS(CAN_PADDING), STATUS(CAN_TOO_MANY_SEGMENTS), STATUS(BAD_CONFIG), STATUS(BAD_FAULT),
};
#undef STATUS

/* --- argument converters: an int in range, or ValueError (PyArg's own "I"/"k" never check) ------ */

static int as_unsigned(PyObject *o, unsigned long long highest, unsigned long long *out) {
    if (!PyLong_Check(o) || PyBool_Check(o)) {
        PyErr_Format(PyExc_TypeError, "expected an int, got %.100s", Py_TYPE(o)->tp_name);
        return 0;
    }
    const unsigned long long v = PyLong_AsUnsignedLongLong(o);
    if (PyErr_Occurred() || v > highest) {
        PyErr_Clear();
        PyErr_Format(PyExc_ValueError, "%R is not an integer in [0, %llu]", o, highest);
        return 0;
    }
    *out = v;
    return 1;
}

static int u16_arg(PyObject *o, void *p) {
    unsigned long long v;
    if (!as_unsigned(o, 0xFFFFu, &v)) {
        return 0;
    }
    *(uint16_t *)p = (uint16_t)v;
    return 1;
}

static int u32_arg(PyObject *o, void *p) {
    unsigned long long v;
    if (!as_unsigned(o, 0xFFFFFFFFu, &v)) {
        return 0;
    }
    *(uint32_t *)p = (uint32_t)v;
    return 1;
}

static int u8_arg(PyObject *o, void *p) {
    unsigned long long v;
    if (!as_unsigned(o, 0xFFu, &v)) {
        return 0;
    }
    *(uint8_t *)p = (uint8_t)v;
    return 1;
}

/* --- functions --------------------------------------------------------------------------------- */

static PyObject *py_crc16(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer data;
    uint16_t seed = PROTO_CRC_STANDARD_SEED;
    if (!PyArg_ParseTuple(args, "y*|O&:crc16", &data, u16_arg, &seed)) {
        return NULL;
    }
    const uint16_t crc = proto_crc16((const uint8_t *)data.buf, (size_t)data.len, seed);
    PyBuffer_Release(&data);
    return PyLong_FromUnsignedLong(crc);
}

static PyObject *py_crc16_seed(PyObject *self, PyObject *args) {
    (void)self;
    uint32_t fingerprint;
    if (!PyArg_ParseTuple(args, "O&:crc16_seed", u32_arg, &fingerprint)) {
        return NULL;
    }
    return PyLong_FromUnsignedLong(proto_crc16_seed(fingerprint));
}

/* A capacity argument: at most `highest`, or the default when None. */
static int capacity_arg(PyObject *o, Py_ssize_t highest, Py_ssize_t fallback, size_t *out) {
    if (o == NULL || o == Py_None) {
        *out = (size_t)fallback;
        return 1;
    }
    const Py_ssize_t v = PyLong_AsSsize_t(o);
    if (v == -1 && PyErr_Occurred()) {
        return 0;
    }
    if (v < 0 || v > highest) {
        PyErr_Format(PyExc_ValueError, "capacity %zd outside [0, %zd]", v, highest);
        return 0;
    }
    *out = (size_t)v;
    return 1;
}

/* (status, bytes) of a C call writing at most `capacity` bytes (default: always enough). */
typedef proto_status (*transcode)(const uint8_t *, size_t, uint8_t *, size_t, size_t *);

static PyObject *transcoded(PyObject *args, const char *format, transcode f, int expand) {
    Py_buffer data;
    PyObject *capacity_obj = NULL;
    if (!PyArg_ParseTuple(args, format, &data, &capacity_obj)) {
        return NULL;
    }
    const size_t n = (size_t)data.len;
    const size_t enough = expand ? n + n / 254u + 2u : n + 1u;
    size_t capacity = 0;
    if (!capacity_arg(capacity_obj, (Py_ssize_t)enough, (Py_ssize_t)enough, &capacity)) {
        PyBuffer_Release(&data);
        return NULL;
    }
    uint8_t *out = PyMem_Malloc(enough);
    if (out == NULL) {
        PyBuffer_Release(&data);
        return PyErr_NoMemory();
    }
    size_t length = 0;
    const proto_status status = f((const uint8_t *)data.buf, n, out, capacity, &length);
    PyBuffer_Release(&data);
    PyObject *result = Py_BuildValue("(iy#)", (int)status, (const char *)out,
                                     (Py_ssize_t)(status == PROTO_OK ? length : 0));
    PyMem_Free(out);
    return result;
}

static PyObject *py_cobs_encode(PyObject *self, PyObject *args) {
    (void)self;
    return transcoded(args, "y*|O:cobs_encode", proto_cobs_encode, 1);
}

static PyObject *py_cobs_decode(PyObject *self, PyObject *args) {
    (void)self;
    return transcoded(args, "y*|O:cobs_decode", proto_cobs_decode, 0);
}

static PyObject *py_encode_frame(PyObject *self, PyObject *args) {
    (void)self;
    uint8_t msg_id, node_id;
    Py_buffer payload;
    uint16_t seed;
    PyObject *capacity_obj = NULL;
    if (!PyArg_ParseTuple(args, "O&O&y*O&|O:encode_frame", u8_arg, &msg_id, u8_arg, &node_id, &payload, u16_arg,
                          &seed, &capacity_obj)) {
        return NULL;
    }
    uint8_t out[PROTO_MAX_WIRE_FRAME];
    size_t capacity = 0;
    if (!capacity_arg(capacity_obj, (Py_ssize_t)sizeof out, (Py_ssize_t)sizeof out, &capacity)) {
        PyBuffer_Release(&payload);
        return NULL;
    }
    size_t length = 0;
    const proto_status status = proto_encode_frame(msg_id, node_id, (const uint8_t *)payload.buf,
                                                   (size_t)payload.len, seed, out, capacity, &length);
    PyBuffer_Release(&payload);
    return Py_BuildValue("(iy#)", (int)status, (const char *)out, (Py_ssize_t)(status == PROTO_OK ? length : 0));
}

static PyObject *frame_tuple(const proto_frame *frame) {
    return Py_BuildValue("(iiy#)", frame->msg_id, frame->node_id, (const char *)frame->payload,
                         (Py_ssize_t)frame->length);
}

static PyObject *py_decode_frame(PyObject *self, PyObject *args) {
    (void)self;
    Py_buffer wire;
    uint16_t seed;
    if (!PyArg_ParseTuple(args, "y*O&:decode_frame", &wire, u16_arg, &seed)) {
        return NULL;
    }
    proto_frame frame = {0};
    const proto_status status = proto_decode_frame((const uint8_t *)wire.buf, (size_t)wire.len, seed, &frame);
    PyBuffer_Release(&wire);
    if (status != PROTO_OK) {
        return Py_BuildValue("(iO)", (int)status, Py_None);
    }
    PyObject *tuple = frame_tuple(&frame);
    if (tuple == NULL) {
        return NULL;
    }
    PyObject *result = Py_BuildValue("(iO)", (int)status, tuple);
    Py_DECREF(tuple);
    return result;
}

/* --- the codec: messages as (msg_id, header values, joint columns) of raw counts ---------------- */

static PyObject *fields_tuple(const proto_field *fields, unsigned count) {
    PyObject *tuple = PyTuple_New((Py_ssize_t)count);
    for (unsigned i = 0; tuple != NULL && i < count; i++) {
        PyObject *item = Py_BuildValue("(iik)", fields[i].wire, fields[i].check, (unsigned long)fields[i].allowed);
        if (item == NULL) {
            Py_CLEAR(tuple);
            break;
        }
        PyTuple_SET_ITEM(tuple, (Py_ssize_t)i, item);
    }
    return tuple;
}

static PyObject *py_layout(PyObject *self, PyObject *args) {
    (void)self;
    uint8_t msg_id;
    if (!PyArg_ParseTuple(args, "O&:layout", u8_arg, &msg_id)) {
        return NULL;
    }
    const proto_layout *layout = proto_layout_of(msg_id);
    if (layout == NULL) {
        Py_RETURN_NONE;
    }
    PyObject *header = fields_tuple(layout->header, layout->header_count);
    PyObject *joint = fields_tuple(layout->joint, layout->joint_count);
    PyObject *result = NULL;
    if (header != NULL && joint != NULL) {
        result = Py_BuildValue("(iiiiOO)", layout->kind, layout->header_size, layout->joint_size,
                               layout->segment_slot, header, joint);
    }
    Py_XDECREF(header);
    Py_XDECREF(joint);
    return result;
}

/* Set field `f` (joint `joint`) of `m` from a Python int that must fit its wire type. */
static int set_from(proto_message *m, const proto_field *f, unsigned joint, PyObject *value, unsigned index) {
    int64_t lowest, highest;
    proto_wire_range(f->wire, &lowest, &highest);
    int overflow = 0;
    const long long v = PyLong_Check(value) ? PyLong_AsLongLongAndOverflow(value, &overflow) : 0;
    if (!PyLong_Check(value) || PyBool_Check(value)) {
        PyErr_Format(PyExc_TypeError, "field %u: expected an int, got %.100s", index, Py_TYPE(value)->tp_name);
        return -1;
    }
    if (v == -1 && PyErr_Occurred()) {
        return -1;
    }
    if (overflow != 0 || v < lowest || v > highest) {
        PyErr_Format(PyExc_ValueError, "field %u: %R is not an integer in [%lld, %lld]", index, value,
                     (long long)lowest, (long long)highest);
        return -1;
    }
    proto_field_set(m, f, joint, (int64_t)v);
    return 0;
}

/* The message `msg_id` of raw values: header a tuple of the header's fields, joints a tuple of one
   column per joint field. An unknown id leaves `m->id` so and the C refuses it; columns of unequal
   length or more than PROTO_MAX_JOINTS set a joint count the C refuses. */
static int message_from(uint8_t msg_id, PyObject *header, PyObject *joints, proto_message *m) {
    m->id = msg_id;
    uint8_t *raw = (uint8_t *)&m->u;
    for (size_t k = 0; k < sizeof m->u; k++) {
        raw[k] = 0u;
    }
    const proto_layout *layout = proto_layout_of(msg_id);
    if (layout == NULL) {
        return 0;
    }
    if (!PyTuple_Check(header) || PyTuple_GET_SIZE(header) != layout->header_count || !PyTuple_Check(joints) ||
        PyTuple_GET_SIZE(joints) != layout->joint_count) {
        PyErr_Format(PyExc_ValueError, "message 0x%02x takes a tuple of %u header values and %u joint columns",
                     msg_id, layout->header_count, layout->joint_count);
        return -1;
    }
    for (unsigned i = 0; i < layout->header_count; i++) {
        if (set_from(m, &layout->header[i], 0u, PyTuple_GET_ITEM(header, i), i) < 0) {
            return -1;
        }
    }
    if (layout->joint_count == 0u) {
        return 0;
    }
    Py_ssize_t count = -1;
    for (unsigned i = 0; i < layout->joint_count; i++) {
        PyObject *column = PyTuple_GET_ITEM(joints, i);
        if (!PyTuple_Check(column)) {
            PyErr_SetString(PyExc_TypeError, "joint columns must be tuples");
            return -1;
        }
        const Py_ssize_t n = PyTuple_GET_SIZE(column);
        count = (i == 0u || n == count) ? n : 0;
    }
    if (count < 1 || count > (Py_ssize_t)PROTO_MAX_JOINTS) {
        proto_set_joints(m, count < 1 ? 0u : (uint8_t)(PROTO_MAX_JOINTS + 1u));
        return 0;
    }
    proto_set_joints(m, (uint8_t)count);
    for (unsigned i = 0; i < layout->joint_count; i++) {
        PyObject *column = PyTuple_GET_ITEM(joints, i);
        for (Py_ssize_t j = 0; j < count; j++) {
            if (set_from(m, &layout->joint[i], (unsigned)j, PyTuple_GET_ITEM(column, j), layout->header_count + i) < 0) {
                return -1;
            }
        }
    }
    return 0;
}

/* (header values, joint columns) of a message. */
static PyObject *message_values(const proto_message *m) {
    const proto_layout *layout = proto_layout_of(m->id);
    if (layout == NULL) {
        return Py_BuildValue("(()())");
    }
    const unsigned joints = proto_joints(m);
    PyObject *header = PyTuple_New(layout->header_count);
    PyObject *columns = PyTuple_New(layout->joint_count);
    if (header == NULL || columns == NULL) {
        goto fail;
    }
    for (unsigned i = 0; i < layout->header_count; i++) {
        PyObject *v = PyLong_FromLongLong(proto_field_get(m, &layout->header[i], 0u));
        if (v == NULL) {
            goto fail;
        }
        PyTuple_SET_ITEM(header, i, v);
    }
    for (unsigned i = 0; i < layout->joint_count; i++) {
        PyObject *column = PyTuple_New((Py_ssize_t)joints);
        if (column == NULL) {
            goto fail;
        }
        PyTuple_SET_ITEM(columns, i, column);
        for (unsigned j = 0; j < joints; j++) {
            PyObject *v = PyLong_FromLongLong(proto_field_get(m, &layout->joint[i], j));
            if (v == NULL) {
                goto fail;
            }
            PyTuple_SET_ITEM(column, j, v);
        }
    }
    PyObject *result = PyTuple_Pack(2, header, columns);
    Py_DECREF(header);
    Py_DECREF(columns);
    return result;
fail:
    Py_XDECREF(header);
    Py_XDECREF(columns);
    return NULL;
}

static PyObject *py_encode(PyObject *self, PyObject *args) {
    (void)self;
    uint8_t msg_id;
    PyObject *header, *joints, *capacity_obj = NULL;
    if (!PyArg_ParseTuple(args, "O&OO|O:encode", u8_arg, &msg_id, &header, &joints, &capacity_obj)) {
        return NULL;
    }
    uint8_t out[PROTO_MAX_PAYLOAD];
    size_t capacity = 0;
    proto_message m;
    if (!capacity_arg(capacity_obj, (Py_ssize_t)sizeof out, (Py_ssize_t)sizeof out, &capacity) ||
        message_from(msg_id, header, joints, &m) < 0) {
        return NULL;
    }
    size_t length = 0;
    const proto_status status = proto_encode(&m, out, capacity, &length);
    return Py_BuildValue("(iy#)", (int)status, (const char *)out, (Py_ssize_t)(status == PROTO_OK ? length : 0));
}

static PyObject *py_decode(PyObject *self, PyObject *args) {
    (void)self;
    uint8_t msg_id;
    Py_buffer payload;
    if (!PyArg_ParseTuple(args, "O&y*:decode", u8_arg, &msg_id, &payload)) {
        return NULL;
    }
    proto_message m;
    proto_where where = {0, 0};
    const proto_status status = proto_decode(msg_id, (const uint8_t *)payload.buf, (size_t)payload.len, &m, &where);
    PyBuffer_Release(&payload);
    PyObject *values = message_values(&m);
    if (values == NULL) {
        return NULL;
    }
    PyObject *result = Py_BuildValue("(iiiO)", (int)status, where.field, where.joint, values);
    Py_DECREF(values);
    return result;
}

/* --- Deframer ---------------------------------------------------------------------------------- */

typedef struct {
    PyObject_HEAD proto_deframer d;
} DeframerObject;

static int deframer_init(DeframerObject *self, PyObject *args, PyObject *kwargs) {
    static char *keywords[] = {"seed", NULL};
    uint16_t seed;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "O&:Deframer", keywords, u16_arg, &seed)) {
        return -1;
    }
    proto_deframer_init(&self->d, seed);
    return 0;
}

static PyObject *deframer_feed(DeframerObject *self, PyObject *args) {
    Py_buffer data;
    if (!PyArg_ParseTuple(args, "y*:feed", &data)) {
        return NULL;
    }
    PyObject *frames = PyList_New(0);
    if (frames == NULL) {
        PyBuffer_Release(&data);
        return NULL;
    }
    const uint8_t *p = (const uint8_t *)data.buf;
    size_t left = (size_t)data.len;
    while (left > 0u) {
        proto_frame frame;
        bool complete = false;
        const size_t taken = proto_deframer_feed(&self->d, p, left, &frame, &complete);
        p += taken;
        left -= taken;
        if (complete) {
            PyObject *tuple = frame_tuple(&frame);
            if (tuple == NULL || PyList_Append(frames, tuple) < 0) {
                Py_XDECREF(tuple);
                Py_DECREF(frames);
                PyBuffer_Release(&data);
                return NULL;
            }
            Py_DECREF(tuple);
        }
    }
    PyBuffer_Release(&data);
    return frames;
}

static PyObject *deframer_counter(DeframerObject *self, void *which) {
    const proto_deframer *d = &self->d;
    switch ((int)(intptr_t)which) {
    case 0:
        return PyLong_FromUnsignedLong(d->frames);
    case 1:
        return PyLong_FromUnsignedLong(d->bad_frames);
    case 2:
        return PyLong_FromUnsignedLong(d->dropped_bytes);
    default:
        return PyLong_FromLong((long)d->last_error);
    }
}

static PyMethodDef deframer_methods[] = {
    {"feed", (PyCFunction)deframer_feed, METH_VARARGS, "feed(data) -> [(msg_id, node_id, payload)]"},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef deframer_getset[] = {
    {"frames", (getter)deframer_counter, NULL, "valid frames", (void *)0},
    {"bad_frames", (getter)deframer_counter, NULL, "frames dropped", (void *)1},
    {"dropped_bytes", (getter)deframer_counter, NULL, "bytes dropped", (void *)2},
    {"last_error", (getter)deframer_counter, NULL, "status of the last bad frame", (void *)3},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject DeframerType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "firmware_sim.firmware._protocol.Deframer",
    .tp_basicsize = sizeof(DeframerObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The C deframer (proto_deframer): Deframer(seed).feed(data) -> frames.",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)deframer_init,
    .tp_methods = deframer_methods,
    .tp_getset = deframer_getset,
};

/* --- CAN --------------------------------------------------------------------------------------- */

static PyObject *py_to_frames(PyObject *self, PyObject *args) {
    (void)self;
    uint8_t msg_id, node_id, tag;
    uint16_t seed;
    PyObject *header, *joints;
    if (!PyArg_ParseTuple(args, "O&OOO&O&O&:to_frames", u8_arg, &msg_id, &header, &joints, u8_arg, &node_id,
                          u16_arg, &seed, u8_arg, &tag)) {
        return NULL;
    }
    proto_message m;
    if (message_from(msg_id, header, joints, &m) < 0) {
        return NULL;
    }
    proto_can_frame frames[PROTO_CAN_MAX_SEGMENTS];
    size_t count = 0;
    const proto_status status = proto_can_to_frames(&m, node_id, seed, tag, frames, &count);
    PyObject *list = PyList_New(0);
    for (size_t k = 0; list != NULL && status == PROTO_OK && k < count; k++) {
        PyObject *frame = Py_BuildValue("(iy#)", frames[k].id, (const char *)frames[k].data,
                                        (Py_ssize_t)frames[k].length);
        if (frame == NULL || PyList_Append(list, frame) < 0) {
            Py_XDECREF(frame);
            Py_CLEAR(list);
            break;
        }
        Py_DECREF(frame);
    }
    if (list == NULL) {
        return NULL;
    }
    PyObject *result = Py_BuildValue("(iO)", (int)status, list);
    Py_DECREF(list);
    return result;
}

typedef struct {
    PyObject_HEAD proto_can_reassembler r;
} ReassemblerObject;

static int reassembler_init(ReassemblerObject *self, PyObject *args, PyObject *kwargs) {
    static char *keywords[] = {"seed", NULL};
    uint16_t seed;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "O&:CanReassembler", keywords, u16_arg, &seed)) {
        return -1;
    }
    proto_can_reassembler_init(&self->r, seed);
    return 0;
}

static PyObject *reassembler_feed(ReassemblerObject *self, PyObject *args) {
    uint32_t arbitration_id;
    Py_buffer data;
    if (!PyArg_ParseTuple(args, "O&y*:feed", u32_arg, &arbitration_id, &data)) {
        return NULL;
    }
    proto_message m;
    uint8_t node = 0;
    const bool complete = proto_can_feed(&self->r, arbitration_id, (const uint8_t *)data.buf, (size_t)data.len,
                                         &node, &m);
    PyBuffer_Release(&data);
    if (!complete) {
        Py_RETURN_NONE;
    }
    PyObject *values = message_values(&m);
    if (values == NULL) {
        return NULL;
    }
    PyObject *result = Py_BuildValue("(iiO)", node, m.id, values);
    Py_DECREF(values);
    return result;
}

static PyObject *reassembler_counter(ReassemblerObject *self, void *which) {
    const proto_can_reassembler *r = &self->r;
    switch ((int)(intptr_t)which) {
    case 0:
        return PyLong_FromUnsignedLong(r->messages);
    case 1:
        return PyLong_FromUnsignedLong(r->bad_frames);
    case 2:
        return PyLong_FromUnsignedLong(r->bad_setpoints);
    default:
        return PyLong_FromLong((long)r->last_error);
    }
}

static PyMethodDef reassembler_methods[] = {
    {"feed", (PyCFunction)reassembler_feed, METH_VARARGS,
     "feed(arbitration_id, data) -> (node_id, msg_id, (header, joint_columns)) or None"},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef reassembler_getset[] = {
    {"messages", (getter)reassembler_counter, NULL, "messages completed", (void *)0},
    {"bad_frames", (getter)reassembler_counter, NULL, "frames that could not be used", (void *)1},
    {"bad_setpoints", (getter)reassembler_counter, NULL, "latches that did not match", (void *)2},
    {"last_error", (getter)reassembler_counter, NULL, "status of the last bad frame", (void *)3},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject ReassemblerType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "firmware_sim.firmware._protocol.CanReassembler",
    .tp_basicsize = sizeof(ReassemblerObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The C CAN reassembler (proto_can_reassembler): CanReassembler(seed).feed(id, data).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)reassembler_init,
    .tp_methods = reassembler_methods,
    .tp_getset = reassembler_getset,
};

/* --- the session endpoint ---------------------------------------------------------------------- */

typedef struct {
    PyObject_HEAD proto_session s;
    PyObject *send, *on_accept, *on_clear, *on_end, *reference, *validate; /* callables, or NULL */
    PyObject *error; /* (type, value, traceback) of the first exception a callback raised in a call */
} SessionObject;

/* A callback raised: keep the first exception, call no more callbacks in this call. */
static void keep_error(SessionObject *self) {
    if (self->error == NULL) {
        PyObject *type, *value, *traceback;
        PyErr_Fetch(&type, &value, &traceback);
        PyErr_NormalizeException(&type, &value, &traceback);
        self->error = Py_BuildValue("(OOO)", type ? type : Py_None, value ? value : Py_None,
                                    traceback ? traceback : Py_None);
        Py_XDECREF(type);
        Py_XDECREF(value);
        Py_XDECREF(traceback);
    }
    PyErr_Clear();
}

/* Raise the kept exception, if any: -1 then. */
static int raise_kept(SessionObject *self) {
    if (self->error == NULL) {
        return 0;
    }
    PyObject *type = PyTuple_GET_ITEM(self->error, 0), *value = PyTuple_GET_ITEM(self->error, 1);
    PyObject *traceback = PyTuple_GET_ITEM(self->error, 2);
    Py_INCREF(type);
    Py_INCREF(value);
    Py_INCREF(traceback);
    PyErr_Restore(type, value == Py_None ? NULL : value, traceback == Py_None ? NULL : traceback);
    if (value == Py_None) {
        Py_DECREF(value);
    }
    if (traceback == Py_None) {
        Py_DECREF(traceback);
    }
    Py_CLEAR(self->error);
    return -1;
}

static PyObject *setpoint_values(const proto_setpoint *sp) {
    proto_message m;
    m.id = PROTO_SETPOINT;
    m.u.setpoint = *sp;
    return message_values(&m);
}

static void call_with(SessionObject *self, PyObject *callable, PyObject *args) {
    if (args == NULL) {
        keep_error(self);
        return;
    }
    PyObject *result = PyObject_CallObject(callable, args);
    Py_DECREF(args);
    if (result == NULL) {
        keep_error(self);
    }
    Py_XDECREF(result);
}

static void hook_send(void *context, const proto_message *m) {
    SessionObject *self = context;
    if (self->error != NULL) {
        return;
    }
    PyObject *values = message_values(m);
    call_with(self, self->send, values ? Py_BuildValue("(iN)", m->id, values) : NULL);
}

static void hook_on_accept(void *context, const proto_setpoint *sp) {
    SessionObject *self = context;
    if (self->error == NULL) {
        PyObject *values = setpoint_values(sp);
        call_with(self, self->on_accept, values ? Py_BuildValue("(N)", values) : NULL);
    }
}

static void hook_on_end(void *context, const proto_setpoint *sp) {
    SessionObject *self = context;
    if (self->error == NULL) {
        PyObject *values = setpoint_values(sp);
        call_with(self, self->on_end, values ? Py_BuildValue("(N)", values) : NULL);
    }
}

static void hook_on_clear(void *context) {
    SessionObject *self = context;
    if (self->error == NULL) {
        call_with(self, self->on_clear, PyTuple_New(0));
    }
}

static void hook_reference(void *context, int32_t position[PROTO_MAX_JOINTS]) {
    SessionObject *self = context;
    if (self->error != NULL) {
        return;
    }
    PyObject *result = PyObject_CallNoArgs(self->reference);
    PyObject *seq = result ? PySequence_Fast(result, "reference() must return a sequence of counts") : NULL;
    Py_XDECREF(result);
    if (seq == NULL) {
        keep_error(self);
        return;
    }
    const Py_ssize_t n = PySequence_Fast_GET_SIZE(seq);
    for (Py_ssize_t j = 0; j < n && j < (Py_ssize_t)PROTO_MAX_JOINTS; j++) {
        int overflow = 0;
        const long long v = PyLong_AsLongLongAndOverflow(PySequence_Fast_GET_ITEM(seq, j), &overflow);
        if ((v == -1 && PyErr_Occurred()) || overflow != 0 || v < INT32_MIN || v > INT32_MAX) {
            if (!PyErr_Occurred()) {
                PyErr_SetString(PyExc_ValueError, "reference(): a count beyond int32");
            }
            keep_error(self);
            break;
        }
        position[j] = (int32_t)v;
    }
    Py_DECREF(seq);
}

static uint8_t hook_validate(void *context, const proto_setpoint *sp) {
    SessionObject *self = context;
    if (self->error != NULL) {
        return PROTO_FAULT_NONE;
    }
    PyObject *values = setpoint_values(sp);
    PyObject *result = values ? PyObject_CallOneArg(self->validate, values) : NULL;
    Py_XDECREF(values);
    if (result == NULL) {
        keep_error(self);
        return PROTO_FAULT_NONE;
    }
    long code = result == Py_None ? 0 : PyLong_AsLong(result);
    Py_DECREF(result);
    if (code == -1 && PyErr_Occurred()) {
        keep_error(self);
        return PROTO_FAULT_NONE;
    }
    return (uint8_t)(code < 0 || code > 255 ? 255 : code);
}

static int optional_callable(PyObject *o, PyObject **out, const char *name) {
    if (o == NULL || o == Py_None) {
        *out = NULL;
        return 0;
    }
    if (!PyCallable_Check(o)) {
        PyErr_Format(PyExc_TypeError, "%s must be callable", name);
        return -1;
    }
    Py_INCREF(o);
    *out = o;
    return 0;
}

static void session_clear_callables(SessionObject *self) {
    Py_CLEAR(self->send);
    Py_CLEAR(self->on_accept);
    Py_CLEAR(self->on_clear);
    Py_CLEAR(self->on_end);
    Py_CLEAR(self->reference);
    Py_CLEAR(self->validate);
    Py_CLEAR(self->error);
}

static int session_init(SessionObject *self, PyObject *args, PyObject *kwargs) {
    static char *keywords[] = {"config", "joint_info", "send", "on_accept", "on_clear", "on_end",
                               "reference", "validate", NULL};
    PyObject *config, *joint_info, *send = NULL, *on_accept = NULL, *on_clear = NULL, *on_end = NULL;
    PyObject *reference = NULL, *validate = NULL;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "OOO|OOOOO:Session", keywords, &config, &joint_info, &send,
                                     &on_accept, &on_clear, &on_end, &reference, &validate)) {
        return -1;
    }
    session_clear_callables(self);
    if (!PyCallable_Check(send)) {
        PyErr_SetString(PyExc_TypeError, "send must be callable");
        return -1;
    }
    Py_INCREF(send);
    self->send = send;
    if (optional_callable(on_accept, &self->on_accept, "on_accept") < 0 ||
        optional_callable(on_clear, &self->on_clear, "on_clear") < 0 ||
        optional_callable(on_end, &self->on_end, "on_end") < 0 ||
        optional_callable(reference, &self->reference, "reference") < 0 ||
        optional_callable(validate, &self->validate, "validate") < 0) {
        return -1;
    }
    proto_session_config c;
    if (!PyArg_ParseTuple(config, "O&O&O&O&O&O&O&;config is (node_id, joint_count, fifo_depth, control_rate_hz, "
                                  "watchdog_ticks, host_timeout_ticks, heartbeat_ticks)",
                          u8_arg, &c.node_id, u8_arg, &c.joint_count, u16_arg, &c.fifo_depth, u16_arg,
                          &c.control_rate_hz, u16_arg, &c.watchdog_ticks, u16_arg, &c.host_timeout_ticks, u16_arg,
                          &c.heartbeat_ticks)) {
        return -1;
    }
    proto_message info;
    const proto_joint_info *limits = NULL;
    if (joint_info != Py_None) {
        PyObject *header, *columns;
        if (!PyArg_ParseTuple(joint_info, "OO;joint_info is (header, joint_columns) of raw counts", &header,
                              &columns) ||
            message_from(PROTO_JOINT_INFO, header, columns, &info) < 0) {
            return -1;
        }
        limits = &info.u.joint_info;
    }
    const proto_session_hooks hooks = {
        self,
        hook_send,
        self->on_accept ? hook_on_accept : NULL,
        self->on_clear ? hook_on_clear : NULL,
        self->on_end ? hook_on_end : NULL,
        self->reference ? hook_reference : NULL,
        self->validate ? hook_validate : NULL,
        NULL, /* event: the reference's log is the Python endpoint's own */
    };
    const proto_status status = proto_session_init(&self->s, &c, limits, &hooks);
    if (status != PROTO_OK) {
        PyErr_SetString(PyExc_ValueError, "the C session endpoint refuses this configuration or these limits");
        return -1;
    }
    return 0;
}

static void session_dealloc(SessionObject *self) {
    session_clear_callables(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *session_service(SessionObject *self, PyObject *args) {
    uint32_t tick;
    PyObject *received;
    if (!PyArg_ParseTuple(args, "O&O:service", u32_arg, &tick, &received)) {
        return NULL;
    }
    PyObject *seq = PySequence_Fast(received, "service() takes a sequence of (msg_id, (header, joint_columns))");
    if (seq == NULL) {
        return NULL;
    }
    proto_session_start_service(&self->s, tick);
    for (Py_ssize_t k = 0; k < PySequence_Fast_GET_SIZE(seq) && self->error == NULL; k++) {
        uint8_t msg_id;
        PyObject *header, *columns;
        proto_message m;
        if (!PyArg_ParseTuple(PySequence_Fast_GET_ITEM(seq, k), "O&(OO)", u8_arg, &msg_id, &header, &columns) ||
            message_from(msg_id, header, columns, &m) < 0) {
            Py_DECREF(seq);
            return NULL;
        }
        proto_session_handle(&self->s, &m);
    }
    Py_DECREF(seq);
    if (self->error == NULL) {
        proto_session_finish_service(&self->s);
    }
    if (raise_kept(self) < 0) {
        return NULL;
    }
    Py_RETURN_NONE;
}

static PyObject *session_take_due(SessionObject *self, PyObject *args) {
    uint32_t tick;
    if (!PyArg_ParseTuple(args, "O&:take_due", u32_arg, &tick)) {
        return NULL;
    }
    proto_setpoint due[PROTO_SESSION_FIFO];
    const size_t n = proto_session_take_due(&self->s, tick, due, PROTO_SESSION_FIFO);
    if (raise_kept(self) < 0) {
        return NULL;
    }
    PyObject *list = PyList_New(0);
    for (size_t k = 0; list != NULL && k < n; k++) {
        PyObject *values = setpoint_values(&due[k]);
        if (values == NULL || PyList_Append(list, values) < 0) {
            Py_XDECREF(values);
            Py_CLEAR(list);
            break;
        }
        Py_DECREF(values);
    }
    return list;
}

static PyObject *session_latch(SessionObject *self, PyObject *args) {
    uint8_t code;
    uint16_t detail = 0;
    if (!PyArg_ParseTuple(args, "O&|O&:latch", u8_arg, &code, u16_arg, &detail)) {
        return NULL;
    }
    const proto_status status = proto_session_latch(&self->s, code, detail);
    if (raise_kept(self) < 0) {
        return NULL;
    }
    return PyLong_FromLong((long)status);
}

static const proto_session *session_of(PyObject *self);

static PyObject *session_fifo(PyObject *self, void *unused) {
    (void)unused;
    const proto_session *s = session_of(self);
    PyObject *list = PyList_New(0);
    for (unsigned k = 0; list != NULL && k < s->fifo_count; k++) {
        PyObject *values = setpoint_values(&s->fifo[(s->fifo_head + k) % PROTO_SESSION_FIFO]);
        if (values == NULL || PyList_Append(list, values) < 0) {
            Py_XDECREF(values);
            Py_CLEAR(list);
            break;
        }
        Py_DECREF(values);
    }
    return list;
}

static PyObject *session_counter(PyObject *self, void *which) {
    const proto_session *s = session_of(self);
    uint32_t deadline = 0;
    switch ((int)(intptr_t)which) {
    case 0:
        return PyLong_FromLong(s->state);
    case 1:
        return PyLong_FromLong(s->faults);
    case 2:
        return PyLong_FromLong(s->expected_seq);
    case 3:
        return PyLong_FromLong(proto_session_credit_limit(s));
    case 4:
        return PyLong_FromUnsignedLong(s->applied);
    case 5:
        return PyLong_FromUnsignedLong(s->retired);
    case 6:
        return PyLong_FromUnsignedLong(s->rejected);
    case 7:
        return PyLong_FromUnsignedLong(s->taken);
    case 8:
        return PyLong_FromUnsignedLong(s->streams_ended);
    case 9:
        return PyLong_FromUnsignedLong(s->streams_ran_dry);
    case 10:
        if (!s->has_session) {
            Py_RETURN_NONE;
        }
        return PyLong_FromLong(s->session);
    case 11:
        return PyLong_FromUnsignedLong(s->tick);
    case 12:
        if (!proto_session_watchdog_deadline(s, &deadline)) {
            Py_RETURN_NONE;
        }
        return PyLong_FromUnsignedLong(deadline);
    default:
        return PyLong_FromLong((long)s->last_error);
    }
}

static PyMethodDef session_methods[] = {
    {"service", (PyCFunction)session_service, METH_VARARGS, "service(tick, [(msg_id, (header, joint_columns))])"},
    {"take_due", (PyCFunction)session_take_due, METH_VARARGS, "take_due(tick) -> [setpoint (header, joint_columns)]"},
    {"latch", (PyCFunction)session_latch, METH_VARARGS, "latch(code, detail=0) -> status"},
    {NULL, NULL, 0, NULL},
};

/* The session's attributes, shared by Session and Device (session_of picks the struct). */
#define COUNTER(name, k, doc) {name, (getter)session_counter, NULL, doc, (void *)(k)}
#define SESSION_GETSET \
    COUNTER("state", 0, "DeviceState"), \
    COUNTER("faults", 1, "FaultFlags latched"), \
    COUNTER("expected_seq", 2, "the setpoint sequence number expected next"), \
    COUNTER("credit_limit", 3, "retired + FIFO depth, mod 2^16"), \
    COUNTER("applied", 4, "setpoints applied in this session, mod 2^32"), \
    COUNTER("retired", 5, "setpoints retired in this session (and fences), mod 2^32"), \
    COUNTER("rejected", 6, "setpoints answered with Reject"), \
    COUNTER("taken", 7, "setpoints applied over every session"), \
    COUNTER("streams_ended", 8, "streams ended by STOP, DISABLE or CLEAR_FAULT"), \
    COUNTER("streams_ran_dry", 9, "streams that ended by themselves"), \
    COUNTER("session", 10, "the open session, or None"), \
    COUNTER("tick", 11, "the tick of the last service"), \
    COUNTER("watchdog_deadline", 12, "the tick the watchdog latches at, or None unless streaming"), \
    COUNTER("last_error", 13, "PROTO_BAD_FAULT once validate answered a code that never latches"), \
    {"fifo", (getter)session_fifo, NULL, "the setpoints in the FIFO, in order", NULL},

static PyGetSetDef session_getset[] = {
    SESSION_GETSET
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject SessionType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "firmware_sim.firmware._protocol.Session",
    .tp_basicsize = sizeof(SessionObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The C session endpoint (proto_session): Session(config, joint_info, send, ...).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)session_init,
    .tp_dealloc = (destructor)session_dealloc,
    .tp_methods = session_methods,
    .tp_getset = session_getset,
};

/* --- the device (device.h): controller, reference, session and link in one -------------------- */

typedef struct {
    PyObject_HEAD
    PyObject *controller, *reference; /* the _control objects whose structs the device drives */
    struct fw_device d;
} DeviceObject;

static PyTypeObject DeviceType;

static const proto_session *session_of(PyObject *self) {
    if (Py_IS_TYPE(self, &DeviceType)) {
        return &((DeviceObject *)self)->d.session;
    }
    return &((SessionObject *)self)->s;
}

/* The struct a _control object holds (its capsule), or NULL with TypeError for anything else. */
static void *struct_of(PyObject *owner, const char *name, const char *what) {
    PyObject *capsule = PyObject_GetAttrString(owner, "_capsule");
    void *pointer = capsule && PyCapsule_IsValid(capsule, name) ? PyCapsule_GetPointer(capsule, name) : NULL;
    Py_XDECREF(capsule);
    if (pointer == NULL) {
        PyErr_Clear();
        PyErr_Format(PyExc_TypeError, "%s must be the C firmware's (firmware_sim.firmware._control), not %.80s", what,
                     Py_TYPE(owner)->tp_name);
    }
    return pointer;
}

static int device_init(DeviceObject *self, PyObject *args, PyObject *kwargs) {
    static char *keywords[] = {"controller", "reference", "config", "joint_info", "link", NULL};
    PyObject *controller, *reference, *config, *joint_info, *link;
    if (!PyArg_ParseTupleAndKeywords(args, kwargs, "OOOOO:Device", keywords, &controller, &reference, &config,
                                     &joint_info, &link)) {
        return -1;
    }
    struct fw_controller *c = struct_of(controller, "firmware_sim.fw_controller", "controller");
    struct fw_reference *r = c ? struct_of(reference, "firmware_sim.fw_reference", "reference") : NULL;
    if (r == NULL) {
        return -1;
    }
    proto_session_config sc;
    if (!PyArg_ParseTuple(config, "O&O&O&O&O&O&O&;config is (node_id, joint_count, fifo_depth, control_rate_hz, "
                                  "watchdog_ticks, host_timeout_ticks, heartbeat_ticks)",
                          u8_arg, &sc.node_id, u8_arg, &sc.joint_count, u16_arg, &sc.fifo_depth, u16_arg,
                          &sc.control_rate_hz, u16_arg, &sc.watchdog_ticks, u16_arg, &sc.host_timeout_ticks, u16_arg,
                          &sc.heartbeat_ticks)) {
        return -1;
    }
    struct fw_device_config dc;
    long adc_range;
    if (!PyArg_ParseTuple(link, "O&O&O&O&O&O&lO&;link is (kind, node_id, seed, rx_per_tick, rx_capacity, "
                                "telemetry_ticks, adc_range_counts, adc_shift)",
                          u8_arg, &dc.link, u8_arg, &dc.node_id, u16_arg, &dc.seed, u16_arg, &dc.rx_per_tick, u16_arg,
                          &dc.rx_capacity, u16_arg, &dc.telemetry_ticks, &adc_range, u8_arg, &dc.adc_shift)) {
        return -1;
    }
    dc.adc_range_counts = adc_range < 0 || adc_range > INT32_MAX ? 0 : (int32_t)adc_range;
    proto_message info;
    PyObject *header, *columns;
    if (!PyArg_ParseTuple(joint_info, "OO;joint_info is (header, joint_columns) of raw counts", &header, &columns) ||
        message_from(PROTO_JOINT_INFO, header, columns, &info) < 0) {
        return -1;
    }
    proto_status session_status;
    if (fw_device_init(&self->d, c, r, &sc, &info.u.joint_info, &dc, &session_status) != FW_DEVICE_OK) {
        PyErr_SetString(PyExc_ValueError, session_status != PROTO_OK
                                              ? "the C session endpoint refuses this configuration or these limits"
                                              : "the C device refuses this link or telemetry configuration");
        return -1;
    }
    Py_INCREF(controller);
    Py_XSETREF(self->controller, controller);
    Py_INCREF(reference);
    Py_XSETREF(self->reference, reference);
    return 0;
}

static void device_dealloc(DeviceObject *self) {
    Py_CLEAR(self->controller);
    Py_CLEAR(self->reference);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int counts3(PyObject *o, int32_t out[FW_JOINTS], const char *what) {
    PyObject *seq = PySequence_Fast(o, what);
    if (seq == NULL) {
        return -1;
    }
    if (PySequence_Fast_GET_SIZE(seq) != FW_JOINTS) {
        Py_DECREF(seq);
        PyErr_Format(PyExc_ValueError, "%s: expected %d values", what, FW_JOINTS);
        return -1;
    }
    for (int j = 0; j < FW_JOINTS; j++) {
        int overflow = 0;
        long long v = PyLong_AsLongLongAndOverflow(PySequence_Fast_GET_ITEM(seq, j), &overflow);
        if ((v == -1 && PyErr_Occurred()) || overflow || v < INT32_MIN || v > INT32_MAX) {
            Py_DECREF(seq);
            if (!PyErr_Occurred()) {
                PyErr_Format(PyExc_ValueError, "%s: a count beyond int32", what);
            }
            return -1;
        }
        out[j] = (int32_t)v;
    }
    Py_DECREF(seq);
    return 0;
}

static PyObject *device_isr(DeviceObject *self, PyObject *counts_obj) {
    int32_t counts[FW_JOINTS];
    if (counts3(counts_obj, counts, "encoder counts") < 0) {
        return NULL;
    }
    if (fw_device_isr(&self->d, counts) != FW_DEVICE_OK) {
        PyErr_SetString(PyExc_ValueError, "the ISR refused the tick (beyond the firmware's tick range)");
        return NULL;
    }
    const int32_t *duty = self->d.controller->duty_q15;
    return Py_BuildValue("(iii)", (int)duty[0], (int)duty[1], (int)duty[2]);
}

static PyObject *device_analyzer(DeviceObject *self, PyObject *args) {
    struct fw_analyzer_counts reading;
    long power;
    long long energy;
    unsigned long power_range;
    if (!PyArg_ParseTuple(args, "lLkO&:analyzer", &power, &energy, &power_range, u8_arg, &reading.flags)) {
        return NULL;
    }
    if (power < INT32_MIN || power > INT32_MAX || power_range > UINT32_MAX) {
        PyErr_SetString(PyExc_ValueError, "analyzer(): power or power_range beyond its field");
        return NULL;
    }
    reading.power = (int32_t)power;
    reading.energy = (int64_t)energy;
    reading.power_range = (uint32_t)power_range;
    fw_device_analyzer(&self->d, &reading);
    Py_RETURN_NONE;
}

static PyObject *device_receive(DeviceObject *self, PyObject *arg) {
    Py_buffer data;
    if (PyObject_GetBuffer(arg, &data, PyBUF_SIMPLE) < 0) {
        return NULL;
    }
    fw_device_receive(&self->d, (const uint8_t *)data.buf, (size_t)data.len);
    PyBuffer_Release(&data);
    Py_RETURN_NONE;
}

static PyObject *device_receive_can(DeviceObject *self, PyObject *args) {
    unsigned long id;
    Py_buffer data;
    int other;
    if (!PyArg_ParseTuple(args, "ky*p:receive_can", &id, &data, &other)) {
        return NULL;
    }
    proto_can_frame frame = {0};
    /* a frame's identifier and length as the reassembler judges them: longer data is what CAN never
       carries, an identifier beyond 11 bits is another kind of frame */
    bool foreign = other || id > 0x7FFu || data.len > 8;
    frame.id = (uint16_t)(id & 0x7FFu);
    frame.length = (uint8_t)(data.len > 8 ? 8 : data.len);
    memcpy(frame.data, data.buf, frame.length);
    PyBuffer_Release(&data);
    fw_device_receive_can(&self->d, &frame, foreign);
    Py_RETURN_NONE;
}

static PyObject *device_tx(DeviceObject *self, PyObject *unused);

static PyObject *device_main_loop(DeviceObject *self, PyObject *args) {
    PyObject *adc_obj;
    unsigned long can_dropped = 0;
    if (!PyArg_ParseTuple(args, "O|k:main_loop", &adc_obj, &can_dropped)) {
        return NULL;
    }
    int32_t adc[FW_JOINTS] = {0, 0, 0};
    if (adc_obj != Py_None && counts3(adc_obj, adc, "ADC counts") < 0) {
        return NULL;
    }
    fw_device_main_loop(&self->d, adc, (uint32_t)(can_dropped & 0xFFFFFFFFu));
    return device_tx(self, NULL);
}

static PyObject *device_tx(DeviceObject *self, PyObject *unused) {
    (void)unused;
    struct fw_device *d = &self->d;
    if (d->tx_frames == 0) {
        return PyList_New(0);
    }
    PyObject *list = PyList_New(d->tx_frames);
    for (uint16_t i = 0; list != NULL && i < d->tx_frames; i++) {
        PyObject *item;
        if (d->config.link == FW_LINK_CAN) {
            item = Py_BuildValue("(iy#)", d->tx_can[i].id, (const char *)d->tx_can[i].data,
                                 (Py_ssize_t)d->tx_can[i].length);
        } else {
            size_t length;
            const uint8_t *frame = fw_device_tx_frame(d, i, &length);
            item = PyBytes_FromStringAndSize((const char *)frame, (Py_ssize_t)length);
        }
        if (item == NULL) {
            Py_CLEAR(list);
            break;
        }
        PyList_SET_ITEM(list, i, item);
    }
    fw_device_tx_clear(d);
    return list;
}

static PyObject *device_events(DeviceObject *self, PyObject *unused) {
    (void)unused;
    struct fw_device *d = &self->d;
    PyObject *list = PyList_New(d->event_count);
    for (uint16_t i = 0; list != NULL && i < d->event_count; i++) {
        const struct fw_device_event *e = &d->events[i];
        PyObject *item = Py_BuildValue("(Likk)", (long long)e->tick, (int)e->kind, (unsigned long)e->a,
                                       (unsigned long)e->b);
        if (item == NULL) {
            Py_CLEAR(list);
            break;
        }
        PyList_SET_ITEM(list, i, item);
    }
    fw_device_events_clear(d);
    return list;
}

static PyObject *device_latch(DeviceObject *self, PyObject *args) {
    uint8_t code;
    uint16_t detail = 0;
    if (!PyArg_ParseTuple(args, "O&|O&:latch", u8_arg, &code, u16_arg, &detail)) {
        return NULL;
    }
    return PyLong_FromLong((long)proto_session_latch(&self->d.session, code, detail));
}

static PyObject *device_counter(DeviceObject *self, void *which) {
    const struct fw_device *d = &self->d;
    switch ((int)(intptr_t)which) {
    case 0:
        return PyBool_FromLong(d->enabled);
    case 1:
        return PyLong_FromLongLong(d->tick);
    case 2:
        return PyLong_FromUnsignedLong(d->rx_dropped);
    case 3:
        return PyLong_FromUnsignedLong(d->bad_messages);
    case 4:
        return PyLong_FromUnsignedLong(d->foreign);
    case 5:
        return PyLong_FromUnsignedLong(d->tx_dropped);
    case 6:
        return PyLong_FromLong(d->saturated);
    case 7:
        return PyLong_FromUnsignedLong(d->deframer.bad_frames + d->reassembler.bad_frames);
    case 8:
        return PyLong_FromLong(d->power);
    case 9:
        return PyLong_FromLong(d->event_count);
    default:
        return PyLong_FromUnsignedLong(d->events_dropped);
    }
}

static PyObject *device_convert(DeviceObject *self, PyObject *args) {
    int kind;
    long value;
    if (!PyArg_ParseTuple(args, "il:convert", &kind, &value)) {
        return NULL;
    }
    if (value < INT32_MIN || value > INT32_MAX) {
        PyErr_SetString(PyExc_ValueError, "convert(): a value beyond int32");
        return NULL;
    }
    const int32_t v = (int32_t)value;
    switch (kind) {
    case 0:
        return PyLong_FromLong(fw_device_angle_counts(&self->d, v));
    case 1:
        return PyLong_FromLong(fw_device_velocity_counts(&self->d, v));
    default:
        return PyLong_FromLong(fw_device_current_counts(&self->d, v));
    }
}

static PyMethodDef device_methods[] = {
    {"isr", (PyCFunction)device_isr, METH_O, "isr(encoder_counts) -> duties (Q15): the next tick's interrupt"},
    {"analyzer", (PyCFunction)device_analyzer, METH_VARARGS, "analyzer(power, energy, power_range, flags): counts"},
    {"receive", (PyCFunction)device_receive, METH_O, "receive(bytes): what the UART received"},
    {"receive_can", (PyCFunction)device_receive_can, METH_VARARGS, "receive_can(id, data, other): one CAN frame"},
    {"main_loop", (PyCFunction)device_main_loop, METH_VARARGS, "main_loop(adc_counts or None, can_dropped=0) -> what to send (as tx())"},
    {"tx", (PyCFunction)device_tx, METH_NOARGS, "what to send, in order: [bytes] or [(id, data)]; then cleared"},
    {"latch", (PyCFunction)device_latch, METH_VARARGS, "latch(code, detail=0) -> status"},
    {"events", (PyCFunction)device_events, METH_NOARGS, "the events since the last call: [(tick, kind, a, b)]"},
    {"convert", (PyCFunction)device_convert, METH_VARARGS,
     "convert(kind, value): Telemetry's counts of a Q28 angle (0), Q16 velocity (1) or ADC count (2)"},
    {NULL, NULL, 0, NULL},
};

#define DEVICE(name, k, doc) {name, (getter)device_counter, NULL, doc, (void *)(k)}
static PyGetSetDef device_getset[] = {
    SESSION_GETSET
    DEVICE("enabled", 0, "the drive's outputs on"),
    DEVICE("device_tick", 1, "the tick of the last ISR (-1 before the first)"),
    DEVICE("rx_dropped", 2, "bytes the receive ring had no room for (serial), mod 2^32"),
    DEVICE("bad_messages", 3, "frames for this node whose message does not decode"),
    DEVICE("foreign", 4, "frames for other nodes, and CAN frames of other kinds"),
    DEVICE("tx_dropped", 5, "messages the transmit buffer had no room for"),
    DEVICE("saturated", 6, "joints saturated since the last Telemetry"),
    DEVICE("bad_frames", 7, "frames the deframer or the CAN reassembler refused"),
    DEVICE("power", 8, "the last analyzer reading's power, µW (INT32_MIN before one)"),
    DEVICE("pending_events", 9, "events held until events() reads them"),
    DEVICE("events_dropped", 10, "events beyond the device's store before a read"),
    {NULL, NULL, NULL, NULL, NULL},
};
#undef DEVICE

static PyTypeObject DeviceType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "firmware_sim.firmware._protocol.Device",
    .tp_basicsize = sizeof(DeviceObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The C device firmware (device.h): Device(controller, reference, config, joint_info, link).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)device_init,
    .tp_dealloc = (destructor)device_dealloc,
    .tp_methods = device_methods,
    .tp_getset = device_getset,
};

/* --- the module -------------------------------------------------------------------------------- */

static PyMethodDef methods[] = {
    {"crc16", py_crc16, METH_VARARGS, "crc16(data, seed=0xFFFF) -> int"},
    {"crc16_seed", py_crc16_seed, METH_VARARGS, "crc16_seed(fingerprint) -> int"},
    {"cobs_encode", py_cobs_encode, METH_VARARGS, "cobs_encode(data, capacity=None) -> (status, bytes)"},
    {"cobs_decode", py_cobs_decode, METH_VARARGS, "cobs_decode(data, capacity=None) -> (status, bytes)"},
    {"encode_frame", py_encode_frame, METH_VARARGS, "encode_frame(msg_id, node_id, payload, seed, capacity=None) -> (status, bytes)"},
    {"decode_frame", py_decode_frame, METH_VARARGS,
     "decode_frame(wire, seed) -> (status, (msg_id, node_id, payload) or None)"},
    {"layout", py_layout, METH_VARARGS,
     "layout(msg_id) -> (kind, header_size, joint_size, segment_slot, header, joint) or None; fields as "
     "(wire, check, allowed)"},
    {"encode", py_encode, METH_VARARGS, "encode(msg_id, header, joint_columns, capacity=None) -> (status, payload)"},
    {"decode", py_decode, METH_VARARGS,
     "decode(msg_id, payload) -> (status, field, joint, (header, joint_columns)): the values as read"},
    {"to_frames", py_to_frames, METH_VARARGS,
     "to_frames(msg_id, header, joint_columns, node_id, seed, tag) -> (status, [(arbitration_id, data)])"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_protocol", "The C device protocol (firmware_sim/firmware/c/protocol.h).", -1, methods,
    NULL, NULL, NULL, NULL,
};

static int add_int(PyObject *m, const char *name, long value) {
    return PyModule_AddIntConstant(m, name, value);
}

PyMODINIT_FUNC PyInit__protocol(void) {
    if (PyType_Ready(&DeframerType) < 0 || PyType_Ready(&ReassemblerType) < 0 || PyType_Ready(&SessionType) < 0 ||
        PyType_Ready(&DeviceType) < 0) {
        return NULL;
    }
    PyObject *m = PyModule_Create(&module);
    if (m == NULL) {
        return NULL;
    }
    PyObject *statuses = PyDict_New();
    if (statuses == NULL) {
        goto fail;
    }
    for (size_t k = 0; k < sizeof STATUSES / sizeof STATUSES[0]; k++) {
        PyObject *value = PyLong_FromLong(STATUSES[k].value);
        if (value == NULL || PyDict_SetItemString(statuses, STATUSES[k].name, value) < 0) {
            Py_XDECREF(value);
            Py_DECREF(statuses);
            goto fail;
        }
        Py_DECREF(value);
    }
    if (PyModule_AddObject(m, "STATUS", statuses) < 0) {
        Py_DECREF(statuses);
        goto fail;
    }
    Py_INCREF(&DeframerType);
    if (PyModule_AddObject(m, "Deframer", (PyObject *)&DeframerType) < 0) {
        Py_DECREF(&DeframerType);
        goto fail;
    }
    Py_INCREF(&ReassemblerType);
    if (PyModule_AddObject(m, "CanReassembler", (PyObject *)&ReassemblerType) < 0) {
        Py_DECREF(&ReassemblerType);
        goto fail;
    }
    Py_INCREF(&SessionType);
    if (PyModule_AddObject(m, "Session", (PyObject *)&SessionType) < 0) {
        Py_DECREF(&SessionType);
        goto fail;
    }
    Py_INCREF(&DeviceType);
    if (PyModule_AddObject(m, "Device", (PyObject *)&DeviceType) < 0) {
        Py_DECREF(&DeviceType);
        goto fail;
    }
    static const struct {
        const char *name;
        long value;
    } EVENTS[] = {{"RAN_DRY", PROTO_EVENT_RAN_DRY}, {"FAULT", PROTO_EVENT_FAULT},
                  {"HELLO_BUSY", PROTO_EVENT_HELLO_BUSY}, {"SESSION_OPENED", PROTO_EVENT_SESSION_OPENED},
                  {"HELLO_REFUSED", PROTO_EVENT_HELLO_REFUSED}, {"FAULTS_CLEARED", PROTO_EVENT_FAULTS_CLEARED},
                  {"STOPPED", PROTO_EVENT_STOPPED}};
    PyObject *events = PyDict_New();
    for (size_t k = 0; events != NULL && k < sizeof EVENTS / sizeof EVENTS[0]; k++) {
        PyObject *value = PyLong_FromLong(EVENTS[k].value);
        if (value == NULL || PyDict_SetItemString(events, EVENTS[k].name, value) < 0) {
            Py_XDECREF(value);
            Py_CLEAR(events);
            break;
        }
        Py_DECREF(value);
    }
    if (events == NULL || PyModule_AddObject(m, "EVENTS", events) < 0) {
        Py_XDECREF(events);
        goto fail;
    }
    if (add_int(m, "SESSION_FIFO", PROTO_SESSION_FIFO) < 0 || add_int(m, "LINK_SERIAL", FW_LINK_SERIAL) < 0 ||
        add_int(m, "LINK_CAN", FW_LINK_CAN) < 0 || add_int(m, "RX_CAPACITY", FW_DEVICE_RX_CAPACITY) < 0 ||
        add_int(m, "RX_CAN", FW_DEVICE_RX_CAN) < 0) {
        goto fail;
    }
    if (add_int(m, "MAX_PAYLOAD", PROTO_MAX_PAYLOAD) < 0 || add_int(m, "MAX_WIRE_FRAME", PROTO_MAX_WIRE_FRAME) < 0 ||
        add_int(m, "MAX_RX_PAYLOAD", PROTO_MAX_RX_PAYLOAD) < 0 || add_int(m, "VERSION", PROTO_VERSION) < 0 ||
        PyModule_AddObject(m, "SCHEMA_FINGERPRINT", PyLong_FromUnsignedLong(PROTO_SCHEMA_FINGERPRINT)) < 0 ||
        add_int(m, "MAX_JOINTS", PROTO_MAX_JOINTS) < 0 || add_int(m, "STREAM_FENCE", PROTO_STREAM_FENCE) < 0 ||
        add_int(m, "SETPOINT_HORIZON", PROTO_SETPOINT_HORIZON) < 0 ||
        add_int(m, "FAULT_FLAGS_MASK", PROTO_FAULT_FLAGS_MASK) < 0 || add_int(m, "W_U8", PROTO_W_U8) < 0 ||
        add_int(m, "W_U16", PROTO_W_U16) < 0 || add_int(m, "W_U32", PROTO_W_U32) < 0 ||
        add_int(m, "W_I16", PROTO_W_I16) < 0 || add_int(m, "W_I32", PROTO_W_I32) < 0 ||
        add_int(m, "W_I64", PROTO_W_I64) < 0 || add_int(m, "C_INT", PROTO_C_INT) < 0 ||
        add_int(m, "C_ENUM", PROTO_C_ENUM) < 0 || add_int(m, "C_FLAGS", PROTO_C_FLAGS) < 0 ||
        add_int(m, "C_FIXED", PROTO_C_FIXED) < 0 || add_int(m, "C_NULLABLE", PROTO_C_NULLABLE) < 0 ||
        add_int(m, "SINGLE", PROTO_SINGLE) < 0 || add_int(m, "SETPOINT_PAIR", PROTO_SETPOINT_PAIR) < 0 ||
        add_int(m, "SEGMENTED", PROTO_SEGMENTED) < 0) {
        goto fail;
    }
    return m;
fail:
    Py_DECREF(m);
    return NULL;
}
