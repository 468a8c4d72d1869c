/*
 * The device side of the armsim protocol in C99: see protocol.h. Freestanding: no libc, no heap, no
 * floating point. Each section names the Python module it follows bit for bit.
 */
#include "protocol.h"

/* --- CRC-16/MCRF4XX (protocol/crc.py): reflected polynomial 0x1021, no final XOR ---------------- */

uint16_t proto_crc16(const uint8_t *data, size_t length, uint16_t seed) {
    uint32_t crc = seed;
    for (size_t i = 0; i < length; i++) {
        crc ^= data[i];
        for (unsigned bit = 0; bit < 8u; bit++) {
            crc = (crc >> 1) ^ (0x8408u & (0u - (crc & 1u))); /* the table's loop, without the table */
        }
    }
    return (uint16_t)crc;
}

uint16_t proto_crc16_seed(uint32_t fingerprint) {
    return (uint16_t)(((fingerprint >> 16) ^ fingerprint) & 0xFFFFu);
}

/* --- COBS (protocol/framing.py: cobs_encode, cobs_decode) ---------------------------------------- */

proto_status proto_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t capacity, size_t *out_length) {
    /* Python: for each block of data.split(b"\x00"), 255 + 254 bytes while it holds 254 or more, then
       len + 1 and the rest (so a block of exactly 254 leaves a trailing 0x01, as the reference's). */
    size_t o = 0;
    size_t start = 0;
    for (size_t i = 0; i <= n; i++) {
        if (i < n && in[i] != 0u) {
            continue;
        }
        size_t block = i - start;
        while (block >= 254u) {
            if (capacity - o < 255u) {
                return PROTO_NO_ROOM;
            }
            out[o++] = 255u;
            for (size_t k = 0; k < 254u; k++) {
                out[o++] = in[start + k];
            }
            start += 254u;
            block -= 254u;
        }
        if (capacity - o < block + 1u) {
            return PROTO_NO_ROOM;
        }
        out[o++] = (uint8_t)(block + 1u);
        for (size_t k = 0; k < block; k++) {
            out[o++] = in[start + k];
        }
        start = i + 1u;
    }
    *out_length = o;
    return PROTO_OK;
}

proto_status proto_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t capacity, size_t *out_length) {
    size_t o = 0;
    size_t i = 0;
    while (i < n) {
        const uint8_t code = in[i];
        if (code == 0u) {
            return PROTO_COBS_ZERO;
        }
        if (code > n - i) { /* i + code > n, without the sum */
            return PROTO_COBS_OVERRUN;
        }
        const size_t end = i + code;
        for (size_t k = i + 1u; k < end; k++) {
            if (in[k] == 0u) {
                return PROTO_COBS_ZERO;
            }
        }
        for (size_t k = i + 1u; k < end; k++) {
            if (o >= capacity) {
                return PROTO_NO_ROOM;
            }
            out[o++] = in[k];
        }
        i = end;
        if (code < 255u && i < n) {
            if (o >= capacity) {
                return PROTO_NO_ROOM;
            }
            out[o++] = 0u;
        }
    }
    *out_length = o;
    return PROTO_OK;
}

/* --- frames (protocol/framing.py: encode_frame, decode_frame, Deframer) --------------------------- */

#define MIN_BODY 4u /* header and CRC */
#define MAX_BODY (2u + PROTO_MAX_PAYLOAD + 2u)

uint16_t proto_frame_seed(uint8_t msg_id, uint16_t seed) {
    return (msg_id == PROTO_HELLO || msg_id == PROTO_DEVICE_INFO) ? PROTO_CRC_STANDARD_SEED : seed;
}

proto_status proto_encode_frame(uint8_t msg_id, uint8_t node_id, const uint8_t *payload, size_t length,
                                uint16_t seed, uint8_t *out, size_t capacity, size_t *out_length) {
    if (length > PROTO_MAX_PAYLOAD) {
        return PROTO_PAYLOAD_TOO_LONG;
    }
    uint8_t body[MAX_BODY];
    body[0] = msg_id;
    body[1] = node_id;
    for (size_t k = 0; k < length; k++) {
        body[2u + k] = payload[k];
    }
    const uint16_t crc = proto_crc16(body, 2u + length, proto_frame_seed(msg_id, seed));
    body[2u + length] = (uint8_t)(crc & 0xFFu);
    body[3u + length] = (uint8_t)(crc >> 8);
    size_t n = 0;
    const proto_status status = proto_cobs_encode(body, length + MIN_BODY, out, capacity, &n);
    if (status != PROTO_OK) {
        return status;
    }
    if (n >= capacity) {
        return PROTO_NO_ROOM;
    }
    out[n] = 0u;
    *out_length = n + 1u;
    return PROTO_OK;
}

proto_status proto_decode_frame(const uint8_t *wire, size_t n, uint16_t seed, proto_frame *frame) {
    if (n > PROTO_MAX_CHUNK) {
        return PROTO_FRAME_TOO_LONG;
    }
    uint8_t body[PROTO_MAX_CHUNK]; /* COBS never decodes to more than it was given */
    size_t length = 0;
    const proto_status status = proto_cobs_decode(wire, n, body, sizeof body, &length);
    if (status != PROTO_OK) {
        return status;
    }
    if (length < MIN_BODY) {
        return PROTO_FRAME_TOO_SHORT;
    }
    const uint16_t crc = (uint16_t)(body[length - 2u] | ((uint16_t)body[length - 1u] << 8));
    if (proto_crc16(body, length - 2u, proto_frame_seed(body[0], seed)) != crc) {
        return PROTO_CRC_MISMATCH;
    }
    frame->msg_id = body[0];
    frame->node_id = body[1];
    frame->length = (uint8_t)(length - MIN_BODY); /* <= PROTO_MAX_RX_PAYLOAD: length < n <= MAX_CHUNK */
    for (size_t k = 0; k < frame->length; k++) {
        frame->payload[k] = body[2u + k];
    }
    return PROTO_OK;
}

void proto_deframer_init(proto_deframer *d, uint16_t seed) {
    d->seed = seed;
    d->length = 0;
    d->overflow = false;
    for (size_t k = 0; k < sizeof d->buffer; k++) {
        d->buffer[k] = 0u;
    }
    d->frames = 0;
    d->bad_frames = 0;
    d->dropped_bytes = 0;
    d->last_error = PROTO_OK;
}

bool proto_deframer_push(proto_deframer *d, uint8_t byte, proto_frame *frame) {
    if (byte != 0u) {
        if (d->overflow) {
            d->dropped_bytes++;
        } else if (d->length < PROTO_MAX_CHUNK) {
            d->buffer[d->length++] = byte;
        } else { /* the byte that makes the run longer than any frame: the run is dropped, counted once */
            d->bad_frames++;
            d->dropped_bytes += (uint32_t)d->length + 1u;
            d->length = 0;
            d->overflow = true;
            d->last_error = PROTO_FRAME_OVERFLOW;
        }
        return false;
    }
    const size_t length = d->length;
    const bool overflow = d->overflow;
    d->length = 0;
    d->overflow = false;
    if (overflow || length == 0u) { /* the end of a dropped run, or an idle line */
        return false;
    }
    const proto_status status = proto_decode_frame(d->buffer, length, d->seed, frame);
    if (status != PROTO_OK) {
        d->bad_frames++;
        d->dropped_bytes += (uint32_t)length + 1u;
        d->last_error = status;
        return false;
    }
    d->frames++;
    return true;
}

size_t proto_deframer_feed(proto_deframer *d, const uint8_t *data, size_t n, proto_frame *frame,
                           bool *complete) {
    *complete = false;
    for (size_t i = 0; i < n; i++) {
        if (proto_deframer_push(d, data[i], frame)) {
            *complete = true;
            return i + 1u;
        }
    }
    return n;
}

/* --- the layouts (protocol/messages.py): one table per message, walked by the codec --------------- */

/* Members of each enum as a bit set (bit v = value v defined). */
#define STATES 0x0Fu   /* DeviceState 0..3 */
#define AXES 0x0Fu     /* JointAxis 0..3 */
#define COMMANDS 0x1Eu /* CommandCode 1..4 */
#define STATUSES 0x03u /* CommandStatus 0..1 */
#define FAULTS 0x7FFu  /* FaultCode 0..10 */
#define ACK_FLAGS (PROTO_ACK_GAP | PROTO_ACK_DUPLICATE)
#define ANALYZER_FLAGS (PROTO_ANALYZER_OVER_RANGE | PROTO_ANALYZER_AUTO_RANGE)

#define FIELD(type, member, wire, check, allowed) \
    { (uint8_t)(wire), (uint8_t)(check), (uint16_t)offsetof(type, member), (uint32_t)(allowed) }
#define INT(type, member, wire) FIELD(type, member, wire, PROTO_C_INT, 0u)
#define COUNT(array) ((uint8_t)(sizeof(array) / sizeof((array)[0])))

static const proto_field HELLO[] = {
    INT(proto_hello, protocol_version, PROTO_W_U8),
    INT(proto_hello, schema_fingerprint, PROTO_W_U32),
    INT(proto_hello, session, PROTO_W_U16),
};
static const proto_field DEVICE_INFO[] = {
    INT(proto_device_info, protocol_version, PROTO_W_U8),
    INT(proto_device_info, schema_fingerprint, PROTO_W_U32),
    INT(proto_device_info, session, PROTO_W_U16),
    INT(proto_device_info, node_id, PROTO_W_U8),
    INT(proto_device_info, fifo_depth, PROTO_W_U16),
    INT(proto_device_info, control_rate_hz, PROTO_W_U16),
    INT(proto_device_info, joint_count, PROTO_W_U8),
    INT(proto_device_info, watchdog_ticks, PROTO_W_U16),
    INT(proto_device_info, host_timeout_ticks, PROTO_W_U16),
    FIELD(proto_device_info, state, PROTO_W_U8, PROTO_C_ENUM, STATES),
    FIELD(proto_device_info, faults, PROTO_W_U16, PROTO_C_FLAGS, PROTO_FAULT_FLAGS_MASK),
};
static const proto_field COMMAND[] = {
    FIELD(proto_command, code, PROTO_W_U8, PROTO_C_ENUM, COMMANDS),
    INT(proto_command, seq, PROTO_W_U8),
};
static const proto_field COMMAND_RESULT[] = {
    FIELD(proto_command_result, code, PROTO_W_U8, PROTO_C_ENUM, COMMANDS),
    INT(proto_command_result, seq, PROTO_W_U8),
    FIELD(proto_command_result, status, PROTO_W_U8, PROTO_C_ENUM, STATUSES),
    FIELD(proto_command_result, state, PROTO_W_U8, PROTO_C_ENUM, STATES),
    INT(proto_command_result, next_seq, PROTO_W_U16),
    INT(proto_command_result, applied, PROTO_W_U16),
};
static const proto_field JOINT_INFO[] = {
    INT(proto_joint_info, session, PROTO_W_U16),
    FIELD(proto_joint_info, velocity_limit, PROTO_W_I16, PROTO_C_FIXED, 0u),
    FIELD(proto_joint_info, position_tolerance, PROTO_W_I32, PROTO_C_FIXED, 0u),
    FIELD(proto_joint_info, natural_frequency, PROTO_W_U32, PROTO_C_NULLABLE, 0u),
    FIELD(proto_joint_info, damping, PROTO_W_U16, PROTO_C_NULLABLE, 0u),
    INT(proto_joint_info, latency_ticks, PROTO_W_U8),
};
static const proto_field JOINT_INFO_JOINT[] = {
    FIELD(proto_joint_info, axis, PROTO_W_U8, PROTO_C_ENUM, AXES),
    FIELD(proto_joint_info, position_min, PROTO_W_I32, PROTO_C_FIXED, 0u),
    FIELD(proto_joint_info, position_max, PROTO_W_I32, PROTO_C_FIXED, 0u),
};
static const proto_field SETPOINT[] = {
    INT(proto_setpoint, seq, PROTO_W_U16),
    INT(proto_setpoint, target_tick, PROTO_W_U32),
};
static const proto_field SETPOINT_JOINT[] = {
    FIELD(proto_setpoint, position, PROTO_W_I32, PROTO_C_FIXED, 0u),
    FIELD(proto_setpoint, velocity, PROTO_W_I16, PROTO_C_FIXED, 0u),
    FIELD(proto_setpoint, torque, PROTO_W_I16, PROTO_C_FIXED, 0u),
};
static const proto_field ACK[] = {
    INT(proto_ack, next_seq, PROTO_W_U16),
    INT(proto_ack, credit_limit, PROTO_W_U16),
    INT(proto_ack, applied, PROTO_W_U16),
    FIELD(proto_ack, flags, PROTO_W_U8, PROTO_C_FLAGS, ACK_FLAGS),
};
static const proto_field REJECT[] = {
    INT(proto_reject, seq, PROTO_W_U16),
    FIELD(proto_reject, reason, PROTO_W_U8, PROTO_C_ENUM, FAULTS),
};
static const proto_field HEARTBEAT[] = {
    INT(proto_heartbeat, tick, PROTO_W_U32),
    FIELD(proto_heartbeat, state, PROTO_W_U8, PROTO_C_ENUM, STATES),
    FIELD(proto_heartbeat, faults, PROTO_W_U16, PROTO_C_FLAGS, PROTO_FAULT_FLAGS_MASK),
};
static const proto_field FAULT_REPORT[] = {
    INT(proto_fault_report, tick, PROTO_W_U32),
    FIELD(proto_fault_report, code, PROTO_W_U8, PROTO_C_ENUM, FAULTS),
    INT(proto_fault_report, active, PROTO_W_U8),
    INT(proto_fault_report, detail, PROTO_W_U16),
};
static const proto_field TELEMETRY[] = {
    INT(proto_telemetry, tick, PROTO_W_U32),
    FIELD(proto_telemetry, supply_power, PROTO_W_I32, PROTO_C_NULLABLE, 0u),
    INT(proto_telemetry, saturated, PROTO_W_U8),
    INT(proto_telemetry, rx_dropped, PROTO_W_U16),
};
static const proto_field TELEMETRY_JOINT[] = {
    FIELD(proto_telemetry, position, PROTO_W_I32, PROTO_C_FIXED, 0u),
    FIELD(proto_telemetry, velocity, PROTO_W_I16, PROTO_C_FIXED, 0u),
    FIELD(proto_telemetry, current, PROTO_W_I16, PROTO_C_FIXED, 0u),
};
static const proto_field ANALYZER_READING[] = {
    INT(proto_analyzer_reading, tick, PROTO_W_U32),
    FIELD(proto_analyzer_reading, power, PROTO_W_I32, PROTO_C_NULLABLE, 0u),
    FIELD(proto_analyzer_reading, energy, PROTO_W_I64, PROTO_C_NULLABLE, 0u),
    FIELD(proto_analyzer_reading, power_range, PROTO_W_U32, PROTO_C_FIXED, 0u),
    FIELD(proto_analyzer_reading, flags, PROTO_W_U8, PROTO_C_FLAGS, ANALYZER_FLAGS),
};
static const proto_field HOST_HEARTBEAT[] = {
    INT(proto_host_heartbeat, count, PROTO_W_U32),
};
static const proto_field STREAM_END[] = {
    INT(proto_stream_end, tick, PROTO_W_U32),
    INT(proto_stream_end, last_seq, PROTO_W_U16),
    INT(proto_stream_end, applied, PROTO_W_U16),
};

/* id, CAN kind, header, header bytes, joint record, its bytes, the joints count's offset, segment slot */
#define PLAIN(id, kind, head, bytes) {(id), (kind), COUNT(head), 0u, (bytes), 0u, 0u, 0u, (head), NULL}
#define PER_JOINT(id, kind, head, bytes, joint, joint_bytes, type, slot) \
    {(id), (kind), COUNT(head), COUNT(joint), (bytes), (joint_bytes), (slot), \
     (uint16_t)offsetof(type, joints), (head), (joint)}

static const proto_layout LAYOUTS[] = {
    PLAIN(PROTO_HELLO, PROTO_SINGLE, HELLO, 7u),
    {PROTO_DEVICE_INFO, PROTO_SEGMENTED, COUNT(DEVICE_INFO), 0u, 20u, 0u, 0u, 0u, DEVICE_INFO, NULL},
    PLAIN(PROTO_COMMAND, PROTO_SINGLE, COMMAND, 2u),
    PLAIN(PROTO_COMMAND_RESULT, PROTO_SINGLE, COMMAND_RESULT, 8u),
    PER_JOINT(PROTO_JOINT_INFO, PROTO_SEGMENTED, JOINT_INFO, 15u, JOINT_INFO_JOINT, 9u, proto_joint_info, 1u),
    PER_JOINT(PROTO_SETPOINT, PROTO_SETPOINT_PAIR, SETPOINT, 6u, SETPOINT_JOINT, 8u, proto_setpoint, 0u),
    PLAIN(PROTO_ACK, PROTO_SINGLE, ACK, 7u),
    PLAIN(PROTO_REJECT, PROTO_SINGLE, REJECT, 3u),
    PLAIN(PROTO_HEARTBEAT, PROTO_SINGLE, HEARTBEAT, 7u),
    PLAIN(PROTO_FAULT_REPORT, PROTO_SINGLE, FAULT_REPORT, 8u),
    PER_JOINT(PROTO_TELEMETRY, PROTO_SEGMENTED, TELEMETRY, 11u, TELEMETRY_JOINT, 8u, proto_telemetry, 2u),
    {PROTO_ANALYZER_READING, PROTO_SEGMENTED, COUNT(ANALYZER_READING), 0u, 21u, 0u, 3u, 0u, ANALYZER_READING,
     NULL},
    PLAIN(PROTO_HOST_HEARTBEAT, PROTO_SINGLE, HOST_HEARTBEAT, 4u),
    PLAIN(PROTO_STREAM_END, PROTO_SINGLE, STREAM_END, 8u),
};

const proto_layout *proto_layout_of(uint8_t msg_id) {
    for (size_t k = 0; k < sizeof LAYOUTS / sizeof LAYOUTS[0]; k++) {
        if (LAYOUTS[k].id == msg_id) {
            return &LAYOUTS[k];
        }
    }
    return NULL;
}

/* --- fields: read and write a struct member through its table entry ------------------------------ */

static unsigned wire_size(uint8_t wire) {
    switch (wire) {
    case PROTO_W_U8:
        return 1u;
    case PROTO_W_U16:
    case PROTO_W_I16:
        return 2u;
    case PROTO_W_U32:
    case PROTO_W_I32:
        return 4u;
    default:
        return 8u;
    }
}

static bool wire_signed(uint8_t wire) {
    return wire == PROTO_W_I16 || wire == PROTO_W_I32 || wire == PROTO_W_I64;
}

void proto_wire_range(uint8_t wire, int64_t *lowest, int64_t *highest) {
    switch (wire) {
    case PROTO_W_U8:
        *lowest = 0;
        *highest = UINT8_MAX;
        return;
    case PROTO_W_U16:
        *lowest = 0;
        *highest = UINT16_MAX;
        return;
    case PROTO_W_U32:
        *lowest = 0;
        *highest = UINT32_MAX;
        return;
    case PROTO_W_I16:
        *lowest = INT16_MIN;
        *highest = INT16_MAX;
        return;
    case PROTO_W_I32:
        *lowest = INT32_MIN;
        *highest = INT32_MAX;
        return;
    default:
        *lowest = INT64_MIN;
        *highest = INT64_MAX;
        return;
    }
}

/* A two's complement bit pattern as the signed value it stands for, without the conversion of an
   out-of-range unsigned value to a signed type (implementation-defined in C99). */
static int64_t signed_of(uint64_t bits, unsigned size) {
    const uint64_t sign = (uint64_t)1u << (8u * size - 1u);
    if ((bits & sign) == 0u) {
        return (int64_t)bits;
    }
    /* bits - 2^(8·size), as (bits - sign) - sign: both parts fit int64 for every size up to 8 */
    return (int64_t)(bits - sign) - (int64_t)(sign - 1u) - 1;
}

/* The bits of a value modulo 2^(8·size) (conversion to unsigned is defined: modulo 2^64). */
static uint64_t bits_of(int64_t value, unsigned size) {
    const uint64_t v = (uint64_t)value;
    return size == 8u ? v : v & (((uint64_t)1u << (8u * size)) - 1u);
}

static const uint8_t *member_at(const proto_message *m, const proto_field *f, unsigned joint) {
    return (const uint8_t *)&m->u + f->offset + (size_t)joint * wire_size(f->wire);
}

int64_t proto_field_get(const proto_message *m, const proto_field *f, unsigned joint) {
    const uint8_t *p = member_at(m, f, joint);
    switch (f->wire) {
    case PROTO_W_U8:
        return *p;
    case PROTO_W_U16:
        return *(const uint16_t *)(const void *)p;
    case PROTO_W_U32:
        return *(const uint32_t *)(const void *)p;
    case PROTO_W_I16:
        return *(const int16_t *)(const void *)p;
    case PROTO_W_I32:
        return *(const int32_t *)(const void *)p;
    default:
        return *(const int64_t *)(const void *)p;
    }
}

void proto_field_set(proto_message *m, const proto_field *f, unsigned joint, int64_t value) {
    uint8_t *p = (uint8_t *)&m->u + f->offset + (size_t)joint * wire_size(f->wire);
    const uint64_t bits = bits_of(value, wire_size(f->wire));
    switch (f->wire) {
    case PROTO_W_U8:
        *p = (uint8_t)bits;
        break;
    case PROTO_W_U16:
        *(uint16_t *)(void *)p = (uint16_t)bits;
        break;
    case PROTO_W_U32:
        *(uint32_t *)(void *)p = (uint32_t)bits;
        break;
    case PROTO_W_I16:
        *(int16_t *)(void *)p = (int16_t)signed_of(bits, 2u);
        break;
    case PROTO_W_I32:
        *(int32_t *)(void *)p = (int32_t)signed_of(bits, 4u);
        break;
    default:
        *(int64_t *)(void *)p = signed_of(bits, 8u);
        break;
    }
}

uint8_t proto_joints(const proto_message *m) {
    const proto_layout *layout = proto_layout_of(m->id);
    if (layout == NULL || layout->joint_count == 0u) {
        return 0u;
    }
    return *((const uint8_t *)&m->u + layout->joints_offset);
}

void proto_set_joints(proto_message *m, uint8_t joints) {
    const proto_layout *layout = proto_layout_of(m->id);
    if (layout != NULL && layout->joint_count != 0u) {
        *((uint8_t *)&m->u + layout->joints_offset) = joints;
    }
}

/* --- the codec (protocol/codec.py) --------------------------------------------------------------- */

#define EXACT ((int64_t)1 << 50) /* 64-bit fixed-point counts stop at +-2^50 (fixed.py: raw_range) */

/* The "no value" code: the most negative value of a signed field, the largest of an unsigned one. */
static int64_t sentinel_of(uint8_t wire) {
    int64_t lowest, highest;
    proto_wire_range(wire, &lowest, &highest);
    return wire_signed(wire) ? lowest : highest;
}

/* The reference's checks of one raw value (codec.py: _decode_expr), in its order. */
static proto_status check_raw(const proto_field *f, int64_t v) {
    switch (f->check) {
    case PROTO_C_ENUM:
        return (v >= 0 && v < 32 && ((f->allowed >> v) & 1u) != 0u) ? PROTO_OK : PROTO_BAD_ENUM;
    case PROTO_C_FLAGS:
        return ((uint64_t)v & ~(uint64_t)f->allowed) == 0u ? PROTO_OK : PROTO_BAD_FLAGS;
    case PROTO_C_FIXED:
    case PROTO_C_NULLABLE: {
        const int64_t sentinel = sentinel_of(f->wire);
        if (f->wire == PROTO_W_I64 && !(-EXACT <= v && v <= EXACT) && v != sentinel) {
            return PROTO_OUT_OF_RANGE;
        }
        return (f->check == PROTO_C_FIXED && v == sentinel) ? PROTO_NO_VALUE : PROTO_OK;
    }
    default:
        return PROTO_OK;
    }
}

static void clear_message(proto_message *m) {
    uint8_t *p = (uint8_t *)&m->u;
    for (size_t k = 0; k < sizeof m->u; k++) {
        p[k] = 0u;
    }
}

static uint64_t get_le(const uint8_t *p, unsigned size) {
    uint64_t v = 0;
    for (unsigned k = size; k-- > 0u;) {
        v = (v << 8) | p[k];
    }
    return v;
}

static void put_le(uint8_t *p, uint64_t v, unsigned size) {
    for (unsigned k = 0; k < size; k++) {
        p[k] = (uint8_t)(v & 0xFFu);
        v >>= 8;
    }
}

static int64_t read_field(const uint8_t *p, uint8_t wire) {
    const unsigned size = wire_size(wire);
    const uint64_t bits = get_le(p, size);
    return wire_signed(wire) ? signed_of(bits, size) : (int64_t)bits;
}

/* Where field `f` of joint `joint` starts in a payload with `header_size` bytes of header. */
static size_t joint_offset(const proto_layout *layout, unsigned field, unsigned joint) {
    size_t offset = layout->header_size + (size_t)joint * layout->joint_size;
    for (unsigned k = 0; k < field; k++) {
        offset += wire_size(layout->joint[k].wire);
    }
    return offset;
}

proto_status proto_decode(uint8_t msg_id, const uint8_t *payload, size_t length, proto_message *out,
                          proto_where *where) {
    const proto_layout *layout = proto_layout_of(msg_id);
    out->id = msg_id;
    clear_message(out);
    if (layout == NULL) {
        return PROTO_UNKNOWN_ID;
    }
    unsigned joints = 0;
    if (layout->joint_count == 0u) {
        if (length != layout->header_size) {
            return PROTO_BAD_LENGTH;
        }
    } else {
        const size_t body = length >= layout->header_size ? length - layout->header_size : 0u;
        joints = (unsigned)(body / layout->joint_size);
        if (length < layout->header_size || body % layout->joint_size != 0u || joints < 1u ||
            joints > PROTO_MAX_JOINTS) {
            return PROTO_BAD_LENGTH;
        }
        proto_set_joints(out, (uint8_t)joints);
    }
    /* Every field as read first (a refusal still shows them all), then the checks, column by column. */
    size_t offset = 0;
    for (unsigned i = 0; i < layout->header_count; i++) {
        proto_field_set(out, &layout->header[i], 0u, read_field(payload + offset, layout->header[i].wire));
        offset += wire_size(layout->header[i].wire);
    }
    for (unsigned i = 0; i < layout->joint_count; i++) {
        for (unsigned j = 0; j < joints; j++) {
            const int64_t v = read_field(payload + joint_offset(layout, i, j), layout->joint[i].wire);
            proto_field_set(out, &layout->joint[i], j, v);
        }
    }
    for (unsigned i = 0; i < layout->header_count; i++) {
        const proto_status status = check_raw(&layout->header[i], proto_field_get(out, &layout->header[i], 0u));
        if (status != PROTO_OK) {
            if (where != NULL) {
                where->field = (uint8_t)i, where->joint = 0u;
            }
            return status;
        }
    }
    for (unsigned i = 0; i < layout->joint_count; i++) {
        for (unsigned j = 0; j < joints; j++) {
            const proto_status status = check_raw(&layout->joint[i], proto_field_get(out, &layout->joint[i], j));
            if (status != PROTO_OK) {
                if (where != NULL) {
                    where->field = (uint8_t)(layout->header_count + i), where->joint = (uint8_t)j;
                }
                return status;
            }
        }
    }
    return PROTO_OK;
}

/* One raw value as the encoder puts it: checked (enums, flags) or saturated (+-2^50). */
static proto_status encodable(const proto_field *f, int64_t *v) {
    if (f->check == PROTO_C_ENUM || f->check == PROTO_C_FLAGS) {
        return check_raw(f, *v);
    }
    if (f->wire == PROTO_W_I64 && f->check != PROTO_C_INT && *v != sentinel_of(f->wire)) {
        *v = *v < -EXACT ? -EXACT : (*v > EXACT ? EXACT : *v);
    }
    return PROTO_OK;
}

proto_status proto_encode(const proto_message *m, uint8_t *out, size_t capacity, size_t *out_length) {
    const proto_layout *layout = proto_layout_of(m->id);
    if (layout == NULL) {
        return PROTO_UNKNOWN_ID;
    }
    unsigned joints = 0;
    if (layout->joint_count != 0u) {
        joints = proto_joints(m);
    }
    /* The reference's order: the header's fields, then the joint count, then joint by joint. */
    uint8_t payload[PROTO_MAX_PAYLOAD];
    size_t offset = 0;
    for (unsigned i = 0; i < layout->header_count; i++) {
        int64_t v = proto_field_get(m, &layout->header[i], 0u);
        const proto_status status = encodable(&layout->header[i], &v);
        if (status != PROTO_OK) {
            return status;
        }
        put_le(payload + offset, bits_of(v, wire_size(layout->header[i].wire)), wire_size(layout->header[i].wire));
        offset += wire_size(layout->header[i].wire);
    }
    if (layout->joint_count != 0u && (joints < 1u || joints > PROTO_MAX_JOINTS)) {
        return PROTO_BAD_JOINTS;
    }
    for (unsigned j = 0; j < joints; j++) {
        for (unsigned i = 0; i < layout->joint_count; i++) {
            int64_t v = proto_field_get(m, &layout->joint[i], j);
            const proto_status status = encodable(&layout->joint[i], &v);
            if (status != PROTO_OK) {
                return status;
            }
            put_le(payload + offset, bits_of(v, wire_size(layout->joint[i].wire)), wire_size(layout->joint[i].wire));
            offset += wire_size(layout->joint[i].wire);
        }
    }
    if (offset > capacity) {
        return PROTO_NO_ROOM;
    }
    for (size_t k = 0; k < offset; k++) {
        out[k] = payload[k];
    }
    *out_length = offset;
    return PROTO_OK;
}

/* --- CAN (protocol/can_mapping.py) --------------------------------------------------------------- */

#define CAN_RECORD 8u          /* a setpoint joint record: position i32, velocity i16, torque i16 */
#define CAN_LATCH 8u           /* seq u16, target_tick u32, crc u16 */
#define SETPOINT_HEAD 6u       /* seq u16, target_tick u32 */
#define MAX_FRAME_TYPE 0x3Fu   /* 6 bits */

proto_status proto_can_id(uint8_t frame_type, uint8_t node_id, uint16_t *id) {
    if (frame_type > MAX_FRAME_TYPE) {
        return PROTO_CAN_UNKNOWN_TYPE;
    }
    if (node_id > PROTO_CAN_MAX_NODE) {
        return PROTO_CAN_BAD_NODE;
    }
    *id = (uint16_t)(((unsigned)frame_type << 5) | node_id);
    return PROTO_OK;
}

/* The latch's CRC: over the joint records in joint order, then seq and target_tick (little-endian). */
static uint16_t latch_crc(const uint8_t *records, size_t length, const uint8_t head[SETPOINT_HEAD], uint16_t seed) {
    return proto_crc16(head, SETPOINT_HEAD, proto_crc16(records, length, seed));
}

static unsigned segments_of(size_t size) {
    const size_t n = (size + PROTO_CAN_SEGMENT_DATA - 1u) / PROTO_CAN_SEGMENT_DATA;
    return n < 1u ? 1u : (unsigned)n;
}

static void frame_of(proto_can_frame *frame, uint16_t id, const uint8_t *data, size_t length) {
    frame->id = id;
    frame->length = (uint8_t)length;
    for (size_t k = 0; k < 8u; k++) {
        frame->data[k] = k < length ? data[k] : 0u;
    }
}

proto_status proto_can_to_frames(const proto_message *m, uint8_t node_id, uint16_t seed, uint8_t tag,
                                 proto_can_frame frames[PROTO_CAN_MAX_SEGMENTS], size_t *count) {
    const proto_layout *layout = proto_layout_of(m->id);
    if (layout == NULL) {
        return PROTO_UNKNOWN_ID;
    }
    uint8_t payload[PROTO_MAX_PAYLOAD];
    size_t length = 0;
    proto_status status = proto_encode(m, payload, sizeof payload, &length);
    if (status != PROTO_OK) {
        return status;
    }
    uint16_t id = 0;
    if (layout->kind == PROTO_SINGLE) {
        status = proto_can_id(m->id, node_id, &id);
        if (status == PROTO_OK) {
            frame_of(&frames[0], id, payload, length);
            *count = 1u;
        }
        return status;
    }
    if (layout->kind == PROTO_SETPOINT_PAIR) {
        const size_t joints = (length - SETPOINT_HEAD) / CAN_RECORD; /* 1..PROTO_MAX_JOINTS: encoded */
        for (size_t j = 0; j < joints; j++) {
            status = proto_can_id((uint8_t)(PROTO_CAN_JOINT_FRAME_BASE + j), node_id, &id);
            if (status != PROTO_OK) {
                return status;
            }
            frame_of(&frames[j], id, payload + SETPOINT_HEAD + j * CAN_RECORD, CAN_RECORD);
        }
        status = proto_can_id(m->id, node_id, &id);
        if (status != PROTO_OK) {
            return status;
        }
        uint8_t latch[CAN_LATCH];
        for (size_t k = 0; k < SETPOINT_HEAD; k++) {
            latch[k] = payload[k];
        }
        const uint16_t crc = latch_crc(payload + SETPOINT_HEAD, length - SETPOINT_HEAD, payload, seed);
        latch[6] = (uint8_t)(crc & 0xFFu);
        latch[7] = (uint8_t)(crc >> 8);
        frame_of(&frames[joints], id, latch, CAN_LATCH);
        *count = joints + 1u;
        return PROTO_OK;
    }
    const unsigned segments = segments_of(length);
    if (segments > PROTO_CAN_MAX_SEGMENTS) {
        return PROTO_CAN_TOO_MANY_SEGMENTS;
    }
    status = proto_can_id(m->id, node_id, &id);
    if (status != PROTO_OK) {
        return status;
    }
    const unsigned last = segments - 1u;
    for (unsigned i = 0; i < segments; i++) {
        uint8_t data[8];
        data[0] = (uint8_t)(((tag & 3u) << 6) | (i << 3) | last);
        for (size_t k = 0; k < PROTO_CAN_SEGMENT_DATA; k++) {
            const size_t at = (size_t)i * PROTO_CAN_SEGMENT_DATA + k;
            data[1u + k] = at < length ? payload[at] : 0u; /* the final segment padded with zeros */
        }
        frame_of(&frames[i], id, data, 8u);
    }
    *count = segments;
    return PROTO_OK;
}

void proto_can_reassembler_init(proto_can_reassembler *r, uint16_t seed) {
    uint8_t *p = (uint8_t *)r;
    for (size_t k = 0; k < sizeof *r; k++) {
        p[k] = 0u;
    }
    r->seed = seed;
    r->last_error = PROTO_OK;
}

static void count_bad(proto_can_reassembler *r, proto_status status) {
    r->bad_frames++;
    r->last_error = status;
}

/* The only valid payload length of a segmented message that takes `segments` segments, or 0. */
static size_t size_for_segments(const proto_layout *layout, unsigned segments) {
    if (layout->joint_count == 0u) {
        return segments_of(layout->header_size) == segments ? layout->header_size : 0u;
    }
    for (unsigned n = 1; n <= PROTO_MAX_JOINTS; n++) {
        const size_t size = layout->header_size + (size_t)n * layout->joint_size;
        if (segments_of(size) == segments) {
            return size;
        }
    }
    return 0u;
}

static proto_status take_latch(proto_can_reassembler *r, uint8_t node, const uint8_t *data, size_t length,
                               proto_message *out) {
    if (length != CAN_LATCH) {
        return PROTO_CAN_LATCH_LENGTH;
    }
    const uint8_t held = r->held[node];
    r->held[node] = 0u; /* forgotten either way */
    unsigned count = 0;
    while (count < PROTO_MAX_JOINTS && (held >> count) & 1u) {
        count++;
    }
    uint8_t payload[SETPOINT_HEAD + PROTO_MAX_JOINTS * CAN_RECORD];
    for (size_t k = 0; k < SETPOINT_HEAD; k++) {
        payload[k] = data[k];
    }
    for (unsigned j = 0; j < count; j++) {
        for (size_t k = 0; k < CAN_RECORD; k++) {
            payload[SETPOINT_HEAD + j * CAN_RECORD + k] = r->records[node][j][k];
        }
    }
    const size_t records = (size_t)count * CAN_RECORD;
    const uint16_t crc = (uint16_t)(data[6] | ((uint16_t)data[7] << 8));
    if (count == 0u || held != (uint8_t)((1u << count) - 1u) ||
        latch_crc(payload + SETPOINT_HEAD, records, data, r->seed) != crc) {
        r->bad_setpoints++;
        return PROTO_CAN_LATCH_MISMATCH;
    }
    return proto_decode(PROTO_SETPOINT, payload, SETPOINT_HEAD + records, out, NULL);
}

static proto_status take_segment(proto_can_reassembler *r, const proto_layout *layout, uint8_t node,
                                 const uint8_t *data, size_t length, proto_message *out, bool *complete) {
    if (length < 2u || length > 8u) {
        return PROTO_CAN_SEGMENT_LENGTH;
    }
    const unsigned tag = data[0] >> 6, index = (data[0] >> 3) & 7u, last = data[0] & 7u;
    proto_can_transfer *t = &r->transfers[layout->segment_slot][node];
    if (index == 0u) {
        if (t->active) {
            count_bad(r, PROTO_CAN_ABANDONED); /* and the new transfer goes on */
        }
        t->active = true;
        t->tag = (uint8_t)tag;
        t->next_index = 0u;
        t->last = (uint8_t)last;
        t->length = 0u;
    } else if (!t->active || t->tag != tag || t->next_index != index || t->last != last) {
        t->active = false;
        return PROTO_CAN_OUT_OF_ORDER;
    }
    if (index < last && length != 8u) {
        t->active = false;
        return PROTO_CAN_SHORT_SEGMENT;
    }
    /* index == next_index <= last <= 7: at most 8 parts of at most 7 bytes fill `data` */
    for (size_t k = 1; k < length; k++) {
        t->data[t->length++] = data[k];
    }
    t->next_index++;
    if (index < last) {
        return PROTO_OK;
    }
    t->active = false;
    const size_t size = size_for_segments(layout, last + 1u);
    if (size == 0u || t->length < size) {
        return PROTO_CAN_SEGMENT_SIZE;
    }
    for (size_t k = size; k < t->length; k++) {
        if (t->data[k] != 0u) {
            return PROTO_CAN_PADDING;
        }
    }
    *complete = true;
    return proto_decode(layout->id, t->data, size, out, NULL);
}

bool proto_can_feed(proto_can_reassembler *r, uint32_t arbitration_id, const uint8_t *data, size_t length,
                    uint8_t *node, proto_message *out) {
    const uint32_t frame_type = arbitration_id >> 5;
    const uint8_t n = (uint8_t)(arbitration_id & 0x1Fu);
    proto_status status;
    bool complete = false;
    if (frame_type >= PROTO_CAN_JOINT_FRAME_BASE && frame_type < PROTO_CAN_JOINT_FRAME_BASE + PROTO_MAX_JOINTS) {
        if (length != CAN_RECORD) {
            count_bad(r, PROTO_CAN_JOINT_LENGTH);
            return false;
        }
        const unsigned j = frame_type - PROTO_CAN_JOINT_FRAME_BASE;
        for (size_t k = 0; k < CAN_RECORD; k++) {
            r->records[n][j][k] = data[k];
        }
        r->held[n] = (uint8_t)(r->held[n] | (1u << j));
        return false;
    }
    const proto_layout *layout = frame_type <= MAX_FRAME_TYPE ? proto_layout_of((uint8_t)frame_type) : NULL;
    if (layout == NULL) {
        status = PROTO_CAN_UNKNOWN_TYPE;
    } else if (layout->kind == PROTO_SINGLE) {
        status = proto_decode(layout->id, data, length, out, NULL);
        complete = true;
    } else if (layout->kind == PROTO_SETPOINT_PAIR) {
        status = take_latch(r, n, data, length, out);
        complete = true;
    } else {
        status = take_segment(r, layout, n, data, length, out, &complete);
    }
    if (status != PROTO_OK) {
        count_bad(r, status);
        return false;
    }
    if (!complete) {
        return false;
    }
    r->messages++;
    *node = n;
    return true;
}

/* --- the session endpoint (protocol/session/device.py: DeviceEndpoint; protocol/limits.py: Limits) ------- */

#define ANGLE_LIMIT 2147483647 /* ANGLE's raw range is +-(2^31 - 1): INT32_MIN is its no-value code */
#define VELOCITY_LIMIT 32767   /* VELOCITY's */
#define ANGLE_PER_VELOCITY 1000 /* ANGLE counts (1 µrad) per VELOCITY count (1 mrad/s) and second */
#define SEQ_HALF 0x8000u
#define LATCHED_MASK PROTO_FAULT_FLAGS_MASK

void proto_joint_info_unbounded(uint8_t joints, proto_joint_info *out) {
    proto_message m;
    m.id = PROTO_JOINT_INFO;
    clear_message(&m);
    proto_joint_info *info = &m.u.joint_info;
    info->session = 0u;
    info->velocity_limit = VELOCITY_LIMIT;
    info->position_tolerance = 0;
    info->natural_frequency = UINT32_MAX; /* not stated */
    info->damping = UINT16_MAX;           /* not stated */
    info->latency_ticks = 0u;
    info->joints = joints;
    for (unsigned j = 0; j < PROTO_MAX_JOINTS; j++) {
        info->axis[j] = (uint8_t)(j < PROTO_OTHER_AXIS ? j : PROTO_OTHER_AXIS);
        info->position_min[j] = -ANGLE_LIMIT;
        info->position_max[j] = ANGLE_LIMIT;
    }
    *out = *info;
}

static void event(proto_session *s, uint8_t kind, uint32_t a, uint32_t b) {
    if (s->hooks.event != NULL) {
        s->hooks.event(s->hooks.context, kind, a, b);
    }
}

static void send(proto_session *s, const proto_message *m) {
    s->hooks.send(s->hooks.context, m);
}

/* The signed distance a - b of two 16-bit sequence numbers, in [-32768, 32767]. */
static int32_t seq_diff(uint16_t a, uint16_t b) {
    return (int32_t)(((uint32_t)a - b + SEQ_HALF) & 0xFFFFu) - (int32_t)SEQ_HALF;
}

/* The signed distance a - b of two 32-bit ticks, in [-2^31, 2^31 - 1]. */
static int64_t tick_diff(uint32_t a, uint32_t b) {
    return (int64_t)(((uint64_t)a - b + 0x80000000u) & 0xFFFFFFFFu) - 0x80000000;
}

static void reset_stream(proto_session *s) {
    s->fifo_head = 0u;
    s->fifo_count = 0u;
    s->expected_seq = 0u;
    s->retired = 0u;
    s->applied = 0u;
    s->ack_due = false;
    s->ack_flags = 0u;
}

proto_status proto_session_init(proto_session *s, const proto_session_config *config,
                                const proto_joint_info *joint_info, const proto_session_hooks *hooks) {
    uint8_t *p = (uint8_t *)s;
    for (size_t k = 0; k < sizeof *s; k++) {
        p[k] = 0u;
    }
    const proto_session_config *c = config;
    if (c->node_id > PROTO_CAN_MAX_NODE || c->fifo_depth < 1u || c->fifo_depth > PROTO_SESSION_FIFO ||
        c->joint_count < 1u || c->joint_count > PROTO_MAX_JOINTS || c->watchdog_ticks < 1u ||
        c->host_timeout_ticks < 1u || c->heartbeat_ticks < 1u || c->control_rate_hz < 1u ||
        hooks == NULL || hooks->send == NULL) {
        return PROTO_BAD_CONFIG;
    }
    proto_message m;
    m.id = PROTO_JOINT_INFO;
    if (joint_info == NULL) {
        proto_joint_info_unbounded(c->joint_count, &m.u.joint_info);
    } else {
        m.u.joint_info = *joint_info;
    }
    const proto_joint_info *info = &m.u.joint_info;
    if (info->joints != c->joint_count || info->position_tolerance < 0 || info->velocity_limit < 0) {
        return PROTO_BAD_CONFIG; /* the reference's Limits: a tolerance and a velocity limit >= 0 */
    }
    for (unsigned j = 0; j < info->joints; j++) { /* and -(2^31 - 1) <= min <= max <= 2^31 - 1 */
        if (info->position_min[j] < -ANGLE_LIMIT || info->position_min[j] > info->position_max[j]) {
            return PROTO_BAD_CONFIG;
        }
    }
    uint8_t payload[PROTO_MAX_PAYLOAD];
    size_t length = 0;
    if (proto_encode(&m, payload, sizeof payload, &length) != PROTO_OK) { /* it must be announceable */
        return PROTO_BAD_CONFIG;
    }
    s->config = *c;
    s->joint_info = *info;
    s->hooks = *hooks;
    s->state = PROTO_DISABLED;
    s->last_error = PROTO_OK;
    reset_stream(s);
    return PROTO_OK;
}

uint16_t proto_session_credit_limit(const proto_session *s) {
    return (uint16_t)((s->retired + s->config.fifo_depth) & 0xFFFFu);
}

const proto_setpoint *proto_session_peek(const proto_session *s) {
    return s->fifo_count != 0u ? &s->fifo[s->fifo_head] : NULL;
}

bool proto_session_watchdog_deadline(const proto_session *s, uint32_t *deadline) {
    if (s->state != PROTO_STREAMING) {
        return false;
    }
    *deadline = s->last_host_tick + s->config.watchdog_ticks;
    return true;
}

/* Drop the FIFO: what it held counts as retired, so the credit (retired + depth) stays right. */
static void clear_fifo(proto_session *s) {
    s->has_previous = false;
    s->retired += s->fifo_count;
    s->fifo_head = 0u;
    s->fifo_count = 0u;
    if (s->hooks.on_clear != NULL) {
        s->hooks.on_clear(s->hooks.context);
    }
}

/* End the stream's sequence: expected moves on by the fence, and as many count as retired. */
static void fence(proto_session *s) {
    s->expected_seq = (uint16_t)(s->expected_seq + PROTO_STREAM_FENCE);
    s->retired += PROTO_STREAM_FENCE;
    s->streams_ended++;
}

static void send_fault_report(proto_session *s, uint8_t code, uint8_t active, uint16_t detail) {
    proto_message m;
    m.id = PROTO_FAULT_REPORT;
    clear_message(&m);
    m.u.fault_report.tick = s->tick;
    m.u.fault_report.code = code;
    m.u.fault_report.active = active;
    m.u.fault_report.detail = detail;
    send(s, &m);
}

proto_status proto_session_latch(proto_session *s, uint8_t code, uint16_t detail) {
    if (code >= 16u || ((LATCHED_MASK >> code) & 1u) == 0u) {
        return PROTO_BAD_FAULT;
    }
    const uint16_t flag = (uint16_t)(1u << code);
    const bool first = (s->faults & flag) == 0u;
    s->faults = (uint16_t)(s->faults | flag);
    if (s->state != PROTO_DISABLED) {
        s->state = PROTO_FAULT;
    }
    clear_fifo(s);
    if (first) {
        s->details[code] = detail;
        event(s, PROTO_EVENT_FAULT, code, 0u);
        send_fault_report(s, code, 1u, detail);
    }
    return PROTO_OK;
}

/* The lowest latched fault code, or PROTO_FAULT_NONE. */
static uint8_t lowest_fault(uint16_t faults) {
    for (uint8_t code = 1u; code < PROTO_FAULT_NOT_ENABLED; code++) {
        if ((faults >> code) & 1u) {
            return code;
        }
    }
    return PROTO_FAULT_NONE;
}

static bool busy_for(const proto_session *s, uint16_t session) {
    return s->has_session && session != s->session && (s->state == PROTO_STREAMING || s->state == PROTO_HOLDING);
}

static void send_ack(proto_session *s) {
    proto_message m;
    m.id = PROTO_ACK;
    clear_message(&m);
    m.u.ack.next_seq = s->expected_seq;
    m.u.ack.credit_limit = proto_session_credit_limit(s);
    m.u.ack.applied = (uint16_t)(s->applied & 0xFFFFu);
    m.u.ack.flags = s->ack_flags;
    send(s, &m);
    s->ack_due = false;
    s->ack_flags = 0u;
}

static void on_hello(proto_session *s, const proto_hello *hello) {
    const bool compatible = hello->protocol_version == PROTO_VERSION &&
                            hello->schema_fingerprint == PROTO_SCHEMA_FINGERPRINT;
    const bool busy = compatible && busy_for(s, hello->session);
    if (busy) { /* one host at a time: answered with the open session's number, nothing changes */
        event(s, PROTO_EVENT_HELLO_BUSY, hello->session, (uint32_t)s->session | (uint32_t)s->state << 16);
    } else if (compatible && (!s->has_session || hello->session != s->session)) {
        if (s->state == PROTO_STREAMING) {
            s->state = PROTO_HOLDING;
        }
        clear_fifo(s);
        reset_stream(s);
        s->has_session = true;
        s->session = hello->session;
        s->has_last_command = false;
        event(s, PROTO_EVENT_SESSION_OPENED, hello->session, 0u);
    } else if (!compatible) {
        event(s, PROTO_EVENT_HELLO_REFUSED, hello->schema_fingerprint, 0u);
    } /* a repeated Hello only gets its answer again */
    proto_message m;
    m.id = PROTO_DEVICE_INFO;
    clear_message(&m);
    proto_device_info *info = &m.u.device_info;
    info->protocol_version = PROTO_VERSION;
    info->schema_fingerprint = PROTO_SCHEMA_FINGERPRINT;
    info->session = busy ? s->session : hello->session; /* busy: the open session's number */
    info->node_id = s->config.node_id;
    info->fifo_depth = s->config.fifo_depth;
    info->control_rate_hz = s->config.control_rate_hz;
    info->joint_count = s->config.joint_count;
    info->watchdog_ticks = s->config.watchdog_ticks;
    info->host_timeout_ticks = s->config.host_timeout_ticks;
    info->state = s->state;
    info->faults = s->faults;
    send(s, &m);
    if (!compatible || busy) {
        return; /* the peer could not decode the rest (its CRC seed and layouts differ), or waits */
    }
    m.id = PROTO_JOINT_INFO;
    m.u.joint_info = s->joint_info;
    m.u.joint_info.session = hello->session;
    send(s, &m);
    for (uint8_t code = 1u; code < PROTO_FAULT_NOT_ENABLED; code++) { /* faults latched before */
        if ((s->faults >> code) & 1u) {
            send_fault_report(s, code, 1u, s->details[code]);
        }
    }
}

static uint8_t on_command(proto_session *s, uint8_t code) {
    uint8_t status = PROTO_CMD_OK;
    if (!s->has_session) { /* no host has said Hello: nobody may drive the arm */
        return PROTO_CMD_REFUSED;
    }
    if (code == PROTO_ENABLE) {
        if (s->faults != 0u) {
            status = PROTO_CMD_REFUSED; /* and the drive stays as it is */
        } else if (s->state == PROTO_DISABLED) {
            s->state = PROTO_HOLDING;
        }
    } else if (code == PROTO_DISABLE) {
        s->state = PROTO_DISABLED;
        clear_fifo(s);
        fence(s);
    } else if (code == PROTO_CLEAR_FAULT && s->faults == 0u) {
        /* nothing latched: nothing to clear, and a stream goes on */
    } else if (code == PROTO_CLEAR_FAULT) {
        const uint16_t cleared = s->faults;
        s->faults = 0u;
        for (unsigned k = 0; k < PROTO_FAULT_NOT_ENABLED; k++) {
            s->details[k] = 0u;
        }
        if (s->state == PROTO_FAULT) {
            s->state = PROTO_HOLDING;
        }
        for (uint8_t c = 1u; c < PROTO_FAULT_NOT_ENABLED; c++) {
            if ((cleared >> c) & 1u) {
                send_fault_report(s, c, 0u, 0u);
            }
        }
        event(s, PROTO_EVENT_FAULTS_CLEARED, 0u, 0u);
        clear_fifo(s);
        fence(s);
    } else if (code == PROTO_STOP) {
        if (s->state == PROTO_STREAMING) {
            s->state = PROTO_HOLDING;
            event(s, PROTO_EVENT_STOPPED, s->fifo_count, 0u);
        }
        clear_fifo(s);
        fence(s);
        s->ack_due = true;
    }
    return status;
}

static void handle_command(proto_session *s, const proto_command *command) {
    if (s->has_last_command) {
        const unsigned ahead = (unsigned)(command->seq - s->last_command.seq) & 0xFFu;
        if (ahead < 1u || ahead > 0x7Fu) { /* not newer */
            if (command->seq == s->last_command.seq && command->code == s->last_command.code) {
                proto_message m;
                m.id = PROTO_COMMAND_RESULT;
                clear_message(&m);
                m.u.command_result = s->last_command;
                send(s, &m); /* a retry: answered again, not run again */
            }
            return;
        }
    }
    const uint8_t status = on_command(s, command->code);
    proto_command_result *r = &s->last_command;
    r->code = command->code;
    r->seq = command->seq;
    r->status = status;
    r->state = s->state;
    r->next_seq = s->expected_seq;
    r->applied = (uint16_t)(s->applied & 0xFFFFu);
    s->has_last_command = true;
    proto_message m;
    m.id = PROTO_COMMAND_RESULT;
    clear_message(&m);
    m.u.command_result = *r;
    send(s, &m);
}

/* The limit rule on wire counts (Limits.violation_counts): joints in order, position before velocity.
   |bounds| < 2^32: min - tolerance and max + tolerance in int64. */
static uint8_t limit_violation(const proto_session *s, const proto_setpoint *sp) {
    const proto_joint_info *info = &s->joint_info;
    const int64_t tolerance = info->position_tolerance, vmax = info->velocity_limit;
    for (unsigned j = 0; j < sp->joints; j++) {
        const int64_t p = sp->position[j], v = sp->velocity[j];
        if (p < info->position_min[j] - tolerance || p > info->position_max[j] + tolerance) {
            return PROTO_FAULT_POSITION_LIMIT;
        }
        if (v < -vmax || v > vmax) {
            return PROTO_FAULT_VELOCITY_LIMIT;
        }
    }
    return PROTO_FAULT_NONE;
}

/* The implied-speed rule (Limits.step_violation): |after - before| · rate <= velocity · 1000 · ticks
   + tolerance · rate. Bounds, all in int64: velocity <= 2^15 - 1, ticks < 2^31, so the first term
   < 2^15 · 1000 · 2^31 < 2^56; tolerance < 2^31 and rate < 2^16, the second < 2^47; |after - before|
   < 2^32, times rate < 2^48. */
static uint8_t step_violation(const proto_session *s, const int32_t before[PROTO_MAX_JOINTS],
                              const proto_setpoint *sp, int64_t ticks) {
    const int64_t rate = s->config.control_rate_hz;
    const int64_t reach = (int64_t)s->joint_info.velocity_limit * ANGLE_PER_VELOCITY * (ticks > 0 ? ticks : 0) +
                          (int64_t)s->joint_info.position_tolerance * rate;
    for (unsigned j = 0; j < sp->joints; j++) {
        const int64_t moved = (int64_t)sp->position[j] - before[j];
        if ((moved < 0 ? -moved : moved) * rate > reach) {
            return PROTO_FAULT_VELOCITY_LIMIT;
        }
    }
    return PROTO_FAULT_NONE;
}

static void on_setpoint(proto_session *s, const proto_setpoint *sp) {
    s->ack_due = true;
    if (s->state == PROTO_FAULT || s->state == PROTO_DISABLED) {
        const uint8_t lowest = lowest_fault(s->faults);
        proto_message m;
        m.id = PROTO_REJECT;
        clear_message(&m);
        m.u.reject.seq = sp->seq;
        m.u.reject.reason = (s->state == PROTO_DISABLED || lowest == PROTO_FAULT_NONE) ? PROTO_FAULT_NOT_ENABLED : lowest;
        s->rejected++;
        send(s, &m);
        return;
    }
    const int32_t ahead = seq_diff(sp->seq, s->expected_seq);
    if (ahead < 0) {
        s->ack_flags |= PROTO_ACK_DUPLICATE;
        return;
    }
    if (ahead > 0) {
        s->ack_flags |= PROTO_ACK_GAP;
        return;
    }
    uint8_t reason = PROTO_FAULT_NONE;
    const int64_t lead = tick_diff(sp->target_tick, s->tick);
    if (sp->joints != s->config.joint_count || lead > (int64_t)PROTO_SETPOINT_HORIZON) {
        reason = PROTO_FAULT_BAD_SETPOINT;
    } else if (s->fifo_count >= s->config.fifo_depth) {
        reason = PROTO_FAULT_FIFO_OVERFLOW;
    } else {
        reason = limit_violation(s, sp);
        if (reason == PROTO_FAULT_NONE && s->hooks.reference != NULL) {
            if (s->has_previous) { /* the stream's, or the one that ran dry: a late host restarts */
                reason = step_violation(s, s->previous_position, sp, tick_diff(sp->target_tick, s->previous_tick));
            } else {
                int32_t before[PROTO_MAX_JOINTS];
                for (unsigned j = 0; j < PROTO_MAX_JOINTS; j++) {
                    before[j] = sp->position[j]; /* a reference that fills fewer joints moves none */
                }
                s->hooks.reference(s->hooks.context, before);
                reason = step_violation(s, before, sp, lead);
            }
        }
        if (reason == PROTO_FAULT_NONE && s->hooks.validate != NULL) {
            reason = s->hooks.validate(s->hooks.context, sp);
        }
    }
    if (reason != PROTO_FAULT_NONE) {
        proto_message m;
        m.id = PROTO_REJECT;
        clear_message(&m);
        m.u.reject.seq = sp->seq;
        m.u.reject.reason = reason;
        s->rejected++;
        send(s, &m);
        if (proto_session_latch(s, reason, sp->seq) != PROTO_OK) {
            s->last_error = PROTO_BAD_FAULT; /* the reference raises ValueError here */
        }
        return;
    }
    const unsigned tail = ((unsigned)s->fifo_head + s->fifo_count) % PROTO_SESSION_FIFO;
    s->fifo[tail] = *sp;
    s->fifo_count++;
    s->has_previous = true;
    s->previous_tick = sp->target_tick;
    for (unsigned j = 0; j < PROTO_MAX_JOINTS; j++) {
        s->previous_position[j] = j < sp->joints ? sp->position[j] : 0;
    }
    if (s->hooks.on_accept != NULL) {
        s->hooks.on_accept(s->hooks.context, &s->fifo[tail]);
    }
    s->expected_seq = (uint16_t)(s->expected_seq + 1u);
    s->state = PROTO_STREAMING;
}

void proto_session_start_service(proto_session *s, uint32_t tick) {
    s->tick = tick;
}

void proto_session_handle(proto_session *s, const proto_message *m) {
    if (!(m->id == PROTO_HELLO && busy_for(s, m->u.hello.session))) {
        s->last_host_tick = s->tick; /* a refused Hello is no sign of the session's host */
    }
    switch (m->id) {
    case PROTO_SETPOINT:
        on_setpoint(s, &m->u.setpoint);
        break;
    case PROTO_HELLO:
        on_hello(s, &m->u.hello);
        break;
    case PROTO_COMMAND:
        handle_command(s, &m->u.command);
        break;
    default: /* HostHeartbeat: a sign of life; what only a device sends: echoes or foreign traffic */
        break;
    }
}

void proto_session_finish_service(proto_session *s) {
    const uint32_t silent = s->tick - s->last_host_tick; /* ticks never go backwards */
    const uint16_t detail = silent > 0xFFFFu ? 0xFFFFu : (uint16_t)silent;
    if (s->state == PROTO_STREAMING && silent >= s->config.watchdog_ticks) {
        (void)proto_session_latch(s, PROTO_FAULT_WATCHDOG, detail);
    }
    if ((s->state == PROTO_STREAMING || s->state == PROTO_HOLDING) && silent >= s->config.host_timeout_ticks) {
        (void)proto_session_latch(s, PROTO_FAULT_HOST_LOST, detail);
    }
    if (!s->heartbeat_scheduled || tick_diff(s->tick, s->next_heartbeat) >= 0) {
        s->heartbeat_scheduled = true;
        s->next_heartbeat = s->tick + s->config.heartbeat_ticks;
        proto_message m;
        m.id = PROTO_HEARTBEAT;
        clear_message(&m);
        m.u.heartbeat.tick = s->tick;
        m.u.heartbeat.state = s->state;
        m.u.heartbeat.faults = s->faults;
        send(s, &m);
        /* an ack with every heartbeat too: a host whose last ack was lost, with nothing in flight
           and no credit left, would otherwise wait for one forever */
        s->ack_due = s->ack_due || s->has_session;
    }
    if (s->ack_due) {
        send_ack(s);
    }
}

void proto_session_service(proto_session *s, uint32_t tick, const proto_message *received, size_t count) {
    proto_session_start_service(s, tick);
    for (size_t k = 0; k < count; k++) {
        proto_session_handle(s, &received[k]);
    }
    proto_session_finish_service(s);
}

size_t proto_session_take_due(proto_session *s, uint32_t tick, proto_setpoint *due, size_t capacity) {
    if (s->fifo_count == 0u || tick_diff(s->fifo[s->fifo_head].target_tick, tick) > 0 || s->state != PROTO_STREAMING) {
        return 0u;
    }
    size_t n = 0;
    proto_setpoint last = s->fifo[s->fifo_head];
    while (s->fifo_count != 0u && tick_diff(s->fifo[s->fifo_head].target_tick, tick) <= 0) {
        last = s->fifo[s->fifo_head];
        if (due != NULL && n < capacity) {
            due[n] = last;
        }
        n++;
        s->fifo_head = (uint16_t)((s->fifo_head + 1u) % PROTO_SESSION_FIFO);
        s->fifo_count--;
    }
    s->retired += (uint32_t)n;
    s->applied += (uint32_t)n;
    s->taken += (uint32_t)n;
    s->ack_due = true;
    if (s->fifo_count == 0u) {
        s->fifo_head = 0u;
        s->state = PROTO_HOLDING;
        s->streams_ran_dry++;
        event(s, PROTO_EVENT_RAN_DRY, last.seq, 0u);
        if (s->hooks.on_end != NULL) {
            s->hooks.on_end(s->hooks.context, &last);
        }
        proto_message m;
        m.id = PROTO_STREAM_END;
        clear_message(&m);
        m.u.stream_end.tick = tick;
        m.u.stream_end.last_seq = last.seq;
        m.u.stream_end.applied = (uint16_t)(s->applied & 0xFFFFu);
        send(s, &m);
    }
    return n;
}
