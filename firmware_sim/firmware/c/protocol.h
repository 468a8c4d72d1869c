/*
 * The device side of the armsim protocol in C99: the CRC, the serial framing, the codec of every
 * message, the CAN mapping and the session endpoint. Bit for bit the Python reference
 * (protocol/crc.py, protocol/framing.py, protocol/messages.py, protocol/codec.py,
 * protocol/can_mapping.py, protocol/limits.py, DeviceEndpoint in protocol/session/device.py), and held to
 * it by tests/test_firmware_c_protocol.py; docs/PROTOCOL.md is the contract both implement.
 *
 * Freestanding: no heap, no floating point, no libc (only stdint.h, stddef.h, stdbool.h). All state
 * lives in structs the caller owns and passes by pointer; every size is a constant of this header.
 *
 * Physical fields travel as integer wire counts (1 µrad, 1 mrad/s, ...: docs/PROTOCOL.md §2) and
 * this API takes and gives those counts: conversion to and from physical units is the host's.
 * The "no value" code of a field (the most negative value of a signed field, the largest of an
 * unsigned one) passes through as that raw code.
 *
 * Counters are uint32_t and wrap modulo 2^32 (the Python reference's are unbounded).
 */
#ifndef ARMSIM_PROTOCOL_H
#define ARMSIM_PROTOCOL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

/* --- the schema (protocol/messages.py; tests check every value here against it) ---------------- */

#define PROTO_VERSION 1u
#define PROTO_SCHEMA_FINGERPRINT 0xB284D95Eu /* CRC-32 of messages.schema_text() */
#define PROTO_MAX_JOINTS 4u
#define PROTO_STREAM_FENCE 0x400u
#define PROTO_SETPOINT_HORIZON 0xFFFFu

enum proto_msg_id {
    PROTO_HELLO = 0x01,
    PROTO_DEVICE_INFO = 0x02,
    PROTO_COMMAND = 0x03,
    PROTO_COMMAND_RESULT = 0x04,
    PROTO_JOINT_INFO = 0x05,
    PROTO_SETPOINT = 0x10,
    PROTO_ACK = 0x11,
    PROTO_REJECT = 0x12,
    PROTO_HEARTBEAT = 0x13,
    PROTO_FAULT_REPORT = 0x14,
    PROTO_TELEMETRY = 0x15,
    PROTO_ANALYZER_READING = 0x16,
    PROTO_HOST_HEARTBEAT = 0x17,
    PROTO_STREAM_END = 0x1C
};

enum proto_device_state { PROTO_DISABLED = 0, PROTO_HOLDING = 1, PROTO_STREAMING = 2, PROTO_FAULT = 3 };
enum proto_joint_axis { PROTO_BASE_YAW = 0, PROTO_SHOULDER = 1, PROTO_ELBOW = 2, PROTO_OTHER_AXIS = 3 };
enum proto_command_code { PROTO_ENABLE = 1, PROTO_DISABLE = 2, PROTO_CLEAR_FAULT = 3, PROTO_STOP = 4 };
enum proto_command_status { PROTO_CMD_OK = 0, PROTO_CMD_REFUSED = 1 };
enum proto_fault_code {
    PROTO_FAULT_NONE = 0,
    PROTO_FAULT_WATCHDOG = 1,
    PROTO_FAULT_HOST_LOST = 2,
    PROTO_FAULT_FIFO_OVERFLOW = 3,
    PROTO_FAULT_POSITION_LIMIT = 4,
    PROTO_FAULT_VELOCITY_LIMIT = 5,
    PROTO_FAULT_BAD_SETPOINT = 6,
    PROTO_FAULT_OVERCURRENT = 7,
    PROTO_FAULT_SUPPLY = 8,
    PROTO_FAULT_FOLLOWING_ERROR = 9,
    PROTO_FAULT_NOT_ENABLED = 10
};
#define PROTO_FAULT_FLAGS_MASK 0x03FEu /* FaultFlags: bit k = FaultCode k latched, k = 1..9 */
#define PROTO_ACK_GAP 0x01u
#define PROTO_ACK_DUPLICATE 0x02u
#define PROTO_ANALYZER_OVER_RANGE 0x01u
#define PROTO_ANALYZER_AUTO_RANGE 0x02u

/* --- status: what every call answers ----------------------------------------------------------- */

typedef enum proto_status {
    PROTO_OK = 0,
    /* framing (FramingError) */
    PROTO_COBS_ZERO,        /* COBS data contains 0x00 */
    PROTO_COBS_OVERRUN,     /* a COBS block runs past the end of the frame */
    PROTO_FRAME_TOO_LONG,   /* a frame longer than any valid frame (decode_frame) */
    PROTO_FRAME_TOO_SHORT,  /* shorter than header and CRC */
    PROTO_CRC_MISMATCH,     /* damaged, or built from another schema */
    PROTO_FRAME_OVERFLOW,   /* the deframer met a run longer than any valid frame */
    PROTO_PAYLOAD_TOO_LONG, /* encode_frame: more than PROTO_MAX_PAYLOAD bytes */
    PROTO_NO_ROOM,          /* the output buffer is too small */
    /* codec (DecodeError, EncodeError) */
    PROTO_UNKNOWN_ID,   /* a message id nobody defined (UnknownMessageError) */
    PROTO_BAD_LENGTH,   /* a payload length no joint count gives */
    PROTO_BAD_ENUM,     /* a value its enum does not define */
    PROTO_BAD_FLAGS,    /* bits its flag set does not define */
    PROTO_OUT_OF_RANGE, /* a 64-bit fixed-point count beyond +-2^50 */
    PROTO_NO_VALUE,     /* the "no value" code in a field that may not carry it */
    PROTO_BAD_JOINTS,   /* encode: a joint count outside 1..PROTO_MAX_JOINTS */
    /* CAN (DecodeError, EncodeError) */
    PROTO_CAN_BAD_NODE,         /* a node id beyond PROTO_CAN_MAX_NODE */
    PROTO_CAN_JOINT_LENGTH,     /* a setpoint joint frame of other than 8 bytes */
    PROTO_CAN_UNKNOWN_TYPE,     /* a frame type no message or joint record uses */
    PROTO_CAN_LATCH_LENGTH,     /* a latch frame of other than 8 bytes */
    PROTO_CAN_LATCH_MISMATCH,   /* a latch that does not match the joint records received */
    PROTO_CAN_SEGMENT_LENGTH,   /* a segment of fewer than 2 or more than 8 bytes */
    PROTO_CAN_ABANDONED,        /* a transfer abandoned by a new one (counted, the new one goes on) */
    PROTO_CAN_OUT_OF_ORDER,     /* a segment that does not continue its transfer */
    PROTO_CAN_SHORT_SEGMENT,    /* a segment shorter than 8 bytes before the last */
    PROTO_CAN_SEGMENT_SIZE,     /* a transfer whose segment count no payload length has */
    PROTO_CAN_PADDING,          /* padding after the payload that is not zero */
    PROTO_CAN_TOO_MANY_SEGMENTS, /* encode: more than PROTO_CAN_MAX_SEGMENTS segments */
    /* the session endpoint */
    PROTO_BAD_CONFIG, /* a configuration or limits the reference's DeviceConfig and Limits refuse */
    PROTO_BAD_FAULT   /* a fault code that never latches (NONE, NOT_ENABLED, undefined) */
} proto_status;

/* --- CRC-16/MCRF4XX (protocol/crc.py) ---------------------------------------------------------- */

#define PROTO_CRC_STANDARD_SEED 0xFFFFu

uint16_t proto_crc16(const uint8_t *data, size_t length, uint16_t seed);
/* The CRC seed of a 32-bit schema fingerprint: its two halves XORed. */
uint16_t proto_crc16_seed(uint32_t fingerprint);

/* --- serial framing (protocol/framing.py) ------------------------------------------------------ */

#define PROTO_MAX_PAYLOAD 64u
/* COBS(msg_id node_id payload crc) + delimiter: one code byte of overhead below 254 bytes. */
#define PROTO_MAX_WIRE_FRAME (1u + (2u + PROTO_MAX_PAYLOAD + 2u) + 1u + 1u)
/* The most bytes a frame has between delimiters, and the deframer buffers. */
#define PROTO_MAX_CHUNK (PROTO_MAX_WIRE_FRAME - 1u)
/* COBS of n bytes decodes to at most n - 1: a received frame's payload may be one byte longer
   than any sender may send (no message decodes from it). */
#define PROTO_MAX_RX_PAYLOAD (PROTO_MAX_CHUNK - 1u - 4u)

/* Consistent Overhead Byte Stuffing: `out` receives no 0x00. Needs `capacity` >= n + n / 254 + 1;
   PROTO_NO_ROOM otherwise (nothing useful is left in `out`). */
proto_status proto_cobs_encode(const uint8_t *in, size_t n, uint8_t *out, size_t capacity, size_t *out_length);
/* Inverse of proto_cobs_encode; PROTO_COBS_ZERO or PROTO_COBS_OVERRUN on an impossible encoding.
   `capacity` >= n always suffices. */
proto_status proto_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t capacity, size_t *out_length);

/* A frame that passed every check. */
typedef struct proto_frame {
    uint8_t msg_id;
    uint8_t node_id;
    uint8_t length;
    uint8_t payload[PROTO_MAX_RX_PAYLOAD];
} proto_frame;

/* The CRC seed of a message id: `seed`, or the standard seed for the handshake (Hello, DeviceInfo). */
uint16_t proto_frame_seed(uint8_t msg_id, uint16_t seed);
/* One frame for the wire, delimiter included (at most PROTO_MAX_WIRE_FRAME bytes). */
proto_status proto_encode_frame(uint8_t msg_id, uint8_t node_id, const uint8_t *payload, size_t length,
                                uint16_t seed, uint8_t *out, size_t capacity, size_t *out_length);
/* Check and unwrap one frame given without its delimiter. */
proto_status proto_decode_frame(const uint8_t *wire, size_t n, uint16_t seed, proto_frame *frame);

/* Streaming deframer (Python's Deframer, fed a byte at a time): bad frames are dropped and counted,
   it resynchronises at the next 0x00, and a run longer than any frame is discarded as it arrives. */
typedef struct proto_deframer {
    uint16_t seed;
    uint8_t length; /* bytes buffered since the last delimiter */
    bool overflow;  /* the current run is longer than any frame: dropped up to its delimiter */
    uint8_t buffer[PROTO_MAX_CHUNK];
    uint32_t frames;
    uint32_t bad_frames;
    uint32_t dropped_bytes;
    proto_status last_error; /* the reason of the last bad frame, PROTO_OK before any */
} proto_deframer;

void proto_deframer_init(proto_deframer *d, uint16_t seed);
/* Take one byte; true when it completed a valid frame, which is then in `*frame`. */
bool proto_deframer_push(proto_deframer *d, uint8_t byte, proto_frame *frame);
/* Take bytes until `n` are taken or a frame completes: returns how many were taken, and sets
   `*complete` when the last of them completed the frame in `*frame`. */
size_t proto_deframer_feed(proto_deframer *d, const uint8_t *data, size_t n, proto_frame *frame,
                           bool *complete);

/* --- messages (protocol/messages.py): raw wire counts in every field --------------------------- */

typedef struct proto_hello {
    uint8_t protocol_version;
    uint32_t schema_fingerprint;
    uint16_t session;
} proto_hello;

typedef struct proto_device_info {
    uint8_t protocol_version;
    uint32_t schema_fingerprint;
    uint16_t session;
    uint8_t node_id;
    uint16_t fifo_depth;
    uint16_t control_rate_hz;
    uint8_t joint_count;
    uint16_t watchdog_ticks;
    uint16_t host_timeout_ticks;
    uint8_t state;   /* proto_device_state */
    uint16_t faults; /* FaultFlags */
} proto_device_info;

typedef struct proto_command {
    uint8_t code; /* proto_command_code */
    uint8_t seq;
} proto_command;

typedef struct proto_command_result {
    uint8_t code; /* proto_command_code */
    uint8_t seq;
    uint8_t status; /* proto_command_status */
    uint8_t state;  /* proto_device_state */
    uint16_t next_seq;
    uint16_t applied;
} proto_command_result;

typedef struct proto_joint_info {
    uint16_t session;
    int16_t velocity_limit;     /* mrad/s */
    int32_t position_tolerance; /* µrad */
    uint32_t natural_frequency; /* mrad/s; 0xFFFFFFFF = not stated */
    uint16_t damping;           /* thousandths; 0xFFFF = not stated */
    uint8_t latency_ticks;
    uint8_t joints; /* records that follow: 1..PROTO_MAX_JOINTS */
    uint8_t axis[PROTO_MAX_JOINTS];
    int32_t position_min[PROTO_MAX_JOINTS]; /* µrad */
    int32_t position_max[PROTO_MAX_JOINTS]; /* µrad */
} proto_joint_info;

typedef struct proto_setpoint {
    uint16_t seq;
    uint32_t target_tick;
    uint8_t joints;
    int32_t position[PROTO_MAX_JOINTS]; /* µrad */
    int16_t velocity[PROTO_MAX_JOINTS]; /* mrad/s */
    int16_t torque[PROTO_MAX_JOINTS];   /* 10 µN·m */
} proto_setpoint;

typedef struct proto_ack {
    uint16_t next_seq;
    uint16_t credit_limit;
    uint16_t applied;
    uint8_t flags; /* PROTO_ACK_GAP | PROTO_ACK_DUPLICATE */
} proto_ack;

typedef struct proto_reject {
    uint16_t seq;
    uint8_t reason; /* proto_fault_code */
} proto_reject;

typedef struct proto_heartbeat {
    uint32_t tick;
    uint8_t state;   /* proto_device_state */
    uint16_t faults; /* FaultFlags */
} proto_heartbeat;

typedef struct proto_fault_report {
    uint32_t tick;
    uint8_t code; /* proto_fault_code */
    uint8_t active;
    uint16_t detail;
} proto_fault_report;

typedef struct proto_telemetry {
    uint32_t tick;
    int32_t supply_power; /* µW; INT32_MIN = no value */
    uint8_t saturated;
    uint16_t rx_dropped;
    uint8_t joints;
    int32_t position[PROTO_MAX_JOINTS]; /* µrad */
    int16_t velocity[PROTO_MAX_JOINTS]; /* mrad/s */
    int16_t current[PROTO_MAX_JOINTS];  /* 0.1 mA */
} proto_telemetry;

typedef struct proto_analyzer_reading {
    uint32_t tick;
    int32_t power;        /* µW; INT32_MIN = no value */
    int64_t energy;       /* µJ, within +-2^50 (saturated on encode); INT64_MIN = no value */
    uint32_t power_range; /* µW */
    uint8_t flags;        /* PROTO_ANALYZER_* */
} proto_analyzer_reading;

typedef struct proto_host_heartbeat {
    uint32_t count;
} proto_host_heartbeat;

typedef struct proto_stream_end {
    uint32_t tick;
    uint16_t last_seq;
    uint16_t applied;
} proto_stream_end;

typedef struct proto_message {
    uint8_t id; /* proto_msg_id: which member of `u` holds the message */
    union {
        proto_hello hello;
        proto_device_info device_info;
        proto_command command;
        proto_command_result command_result;
        proto_joint_info joint_info;
        proto_setpoint setpoint;
        proto_ack ack;
        proto_reject reject;
        proto_heartbeat heartbeat;
        proto_fault_report fault_report;
        proto_telemetry telemetry;
        proto_analyzer_reading analyzer_reading;
        proto_host_heartbeat host_heartbeat;
        proto_stream_end stream_end;
    } u;
} proto_message;

/* --- the codec (protocol/codec.py) ------------------------------------------------------------- */

/* Which field a decode refused: its index in the layout (header fields first, then the joint
   record's) and, for a joint field, the joint. Fields are checked as Python checks them: the header
   in order, then each joint field over every joint (column by column). */
typedef struct proto_where {
    uint8_t field;
    uint8_t joint;
} proto_where;

/* Parse a payload into `*out` (all of it written: unused joints are zero). On a refusal `*out` holds
   every field as read and `*where` (if not NULL) says which field was refused. */
proto_status proto_decode(uint8_t msg_id, const uint8_t *payload, size_t length, proto_message *out,
                          proto_where *where);
/* The payload of `*m` (at most PROTO_MAX_PAYLOAD bytes). Refuses an undefined enum value or flag,
   a joint count outside 1..PROTO_MAX_JOINTS; saturates a 64-bit count to +-2^50. */
proto_status proto_encode(const proto_message *m, uint8_t *out, size_t capacity, size_t *out_length);

/* The layouts as data (the binding and the tests read them; the codec walks them). */
typedef enum proto_wire { PROTO_W_U8, PROTO_W_U16, PROTO_W_U32, PROTO_W_I16, PROTO_W_I32, PROTO_W_I64 } proto_wire;
typedef enum proto_check {
    PROTO_C_INT,      /* a plain integer */
    PROTO_C_ENUM,     /* `allowed` has bit v set for each member v */
    PROTO_C_FLAGS,    /* `allowed` is the mask of the defined bits */
    PROTO_C_FIXED,    /* fixed point: the "no value" code is refused */
    PROTO_C_NULLABLE  /* fixed point that may carry "no value" */
} proto_check;
typedef enum proto_kind { PROTO_SINGLE, PROTO_SETPOINT_PAIR, PROTO_SEGMENTED } proto_kind;

typedef struct proto_field {
    uint8_t wire;    /* proto_wire */
    uint8_t check;   /* proto_check */
    uint16_t offset; /* offsetof the member (of the array, for a joint field) in its message struct */
    uint32_t allowed;
} proto_field;

typedef struct proto_layout {
    uint8_t id;
    uint8_t kind;          /* proto_kind on CAN */
    uint8_t header_count;  /* fields in the header */
    uint8_t joint_count;   /* fields in the joint record; 0: not a per-joint message */
    uint8_t header_size;   /* bytes */
    uint8_t joint_size;    /* bytes */
    uint8_t segment_slot;  /* PROTO_SEGMENTED: its index among the segmented messages */
    uint16_t joints_offset; /* offsetof the `joints` count in the struct */
    const proto_field *header;
    const proto_field *joint;
} proto_layout;

#define PROTO_SEGMENTED_MESSAGES 4u /* DeviceInfo, JointInfo, Telemetry, AnalyzerReading */

/* The layout of a message id, or NULL for an id nobody defined. */
const proto_layout *proto_layout_of(uint8_t msg_id);
/* The smallest and largest values of a wire type. */
void proto_wire_range(uint8_t wire, int64_t *lowest, int64_t *highest);
/* One field's value (joint 0 for a header field). */
int64_t proto_field_get(const proto_message *m, const proto_field *f, unsigned joint);
/* Set one field, `value` taken modulo the field's width. */
void proto_field_set(proto_message *m, const proto_field *f, unsigned joint, int64_t value);
/* The joint count of a per-joint message (0 for any other). */
uint8_t proto_joints(const proto_message *m);
void proto_set_joints(proto_message *m, uint8_t joints);

/* --- CAN (protocol/can_mapping.py) ------------------------------------------------------------- */

#define PROTO_CAN_MAX_NODE 31u
#define PROTO_CAN_JOINT_FRAME_BASE 0x18u /* joint k's setpoint record travels as type 0x18 + k */
#define PROTO_CAN_SEGMENT_DATA 7u
#define PROTO_CAN_MAX_SEGMENTS 8u
#define PROTO_CAN_NODES (PROTO_CAN_MAX_NODE + 1u)

typedef struct proto_can_frame {
    uint16_t id; /* 11-bit identifier: type << 5 | node */
    uint8_t length;
    uint8_t data[8];
} proto_can_frame;

/* The identifier of a frame type for a node. */
proto_status proto_can_id(uint8_t frame_type, uint8_t node_id, uint16_t *id);
/* The frames that carry `*m` (at most PROTO_CAN_MAX_SEGMENTS); `tag` numbers segmented transfers. */
proto_status proto_can_to_frames(const proto_message *m, uint8_t node_id, uint16_t seed, uint8_t tag,
                                 proto_can_frame frames[PROTO_CAN_MAX_SEGMENTS], size_t *count);

typedef struct proto_can_transfer {
    bool active;
    uint8_t tag;
    uint8_t next_index;
    uint8_t last;
    uint8_t length;
    uint8_t data[PROTO_CAN_MAX_SEGMENTS * PROTO_CAN_SEGMENT_DATA];
} proto_can_transfer;

/* Python's CanReassembler: joint records per node until their latch, a transfer in progress per
   identifier of a segmented message. About 8 KiB (every node, as the reference keeps). */
typedef struct proto_can_reassembler {
    uint16_t seed;
    uint8_t held[PROTO_CAN_NODES]; /* bit j: joint j's record held since the node's last latch */
    uint8_t records[PROTO_CAN_NODES][PROTO_MAX_JOINTS][8];
    proto_can_transfer transfers[PROTO_SEGMENTED_MESSAGES][PROTO_CAN_NODES];
    uint32_t messages;
    uint32_t bad_frames;
    uint32_t bad_setpoints;
    proto_status last_error; /* the reason of the last bad frame, PROTO_OK before any */
} proto_can_reassembler;

void proto_can_reassembler_init(proto_can_reassembler *r, uint16_t seed);
/* Take one received frame; true when it completed a message, then in `*node` and `*out`. */
bool proto_can_feed(proto_can_reassembler *r, uint32_t arbitration_id, const uint8_t *data, size_t length,
                    uint8_t *node, proto_message *out);

/* --- the session endpoint (protocol/session/device.py: DeviceEndpoint) ----------------------------------- */

/* The most setpoints the FIFO holds (a session's fifo_depth is at most this). */
#ifndef PROTO_SESSION_FIFO
#define PROTO_SESSION_FIFO 64u
#endif

/* The device's session parameters (DeviceConfig): times in ticks, each 1..65535. */
typedef struct proto_session_config {
    uint8_t node_id;     /* 0..PROTO_CAN_MAX_NODE */
    uint8_t joint_count; /* 1..PROTO_MAX_JOINTS */
    uint16_t fifo_depth; /* 1..PROTO_SESSION_FIFO */
    uint16_t control_rate_hz;
    uint16_t watchdog_ticks;
    uint16_t host_timeout_ticks;
    uint16_t heartbeat_ticks;
} proto_session_config;

/* What the endpoint calls: `send` for every message it sends (required); the rest may be NULL.
   `reference` fills where the firmware's reference is now (ANGLE counts per joint): with it the
   speed a setpoint implies is judged too. `validate` may refuse a setpoint for further reasons: a
   latching fault code, or PROTO_FAULT_NONE to accept. */
typedef struct proto_session_hooks {
    void *context;
    void (*send)(void *context, const proto_message *m);
    void (*on_accept)(void *context, const proto_setpoint *sp);
    void (*on_clear)(void *context);
    void (*on_end)(void *context, const proto_setpoint *last);
    void (*reference)(void *context, int32_t position[PROTO_MAX_JOINTS]);
    uint8_t (*validate)(void *context, const proto_setpoint *sp);
    /* `event` (may be NULL) is told what the reference writes to its readable log (DeviceEndpoint's
       events, protocol.session.DeviceEvent): the kind, at the session's tick, with its values. */
    void (*event)(void *context, uint8_t kind, uint32_t a, uint32_t b);
} proto_session_hooks;

/* The kinds of event (protocol.session.DeviceEvent) and their values a, b. */
enum proto_event {
    PROTO_EVENT_RAN_DRY = 1,        /* a: the last setpoint's seq */
    PROTO_EVENT_FAULT = 2,          /* a: the fault code latched */
    PROTO_EVENT_HELLO_BUSY = 3,     /* a: the refused Hello's session, b: the open one | its state << 16 */
    PROTO_EVENT_SESSION_OPENED = 4, /* a: the session */
    PROTO_EVENT_HELLO_REFUSED = 5,  /* a: the Hello's schema fingerprint */
    PROTO_EVENT_FAULTS_CLEARED = 6,
    PROTO_EVENT_STOPPED = 7 /* a: the setpoints dropped */
};

/* The device's side of the session, driven by the firmware's ticks: each tick the firmware calls
   proto_session_service (or its three parts) with what it received, then proto_session_take_due.
   Ticks are uint32_t and must not go backwards; the arithmetic on them is modulo 2^32, as the
   reference's is on the wire (the reference's own tick is unbounded: the two agree while the tick
   is below 2^32). */
typedef struct proto_session {
    proto_session_config config;
    proto_joint_info joint_info; /* what the device announces; its limits judge every setpoint */
    proto_session_hooks hooks;
    uint8_t state;   /* proto_device_state */
    uint16_t faults; /* FaultFlags */
    uint16_t details[PROTO_FAULT_NOT_ENABLED]; /* the detail each latched fault latched with */
    proto_setpoint fifo[PROTO_SESSION_FIFO];
    uint16_t fifo_head;
    uint16_t fifo_count;
    bool has_previous; /* the stream's last setpoint accepted since the FIFO was last dropped */
    uint32_t previous_tick;
    int32_t previous_position[PROTO_MAX_JOINTS];
    uint32_t tick;
    uint16_t expected_seq;
    uint32_t retired; /* since the session began, mod 2^32: taken, dropped or fenced */
    uint32_t applied; /* since the session began, mod 2^32: taken from the FIFO at their target tick */
    bool ack_due;
    uint8_t ack_flags;
    uint32_t last_host_tick;
    bool heartbeat_scheduled; /* false until the first heartbeat, which the first service sends */
    uint32_t next_heartbeat;
    bool has_session;
    uint16_t session;
    bool has_last_command;
    proto_command_result last_command;
    uint32_t rejected;        /* setpoints answered with Reject */
    uint32_t taken;           /* setpoints applied, over every session */
    uint32_t streams_ended;   /* by STOP, DISABLE or CLEAR_FAULT, over every session */
    uint32_t streams_ran_dry; /* ended by themselves (StreamEnd), over every session */
    proto_status last_error;  /* PROTO_BAD_FAULT once `validate` answered a code that does not latch */
} proto_session;

/* `joint_info` NULL: no limits beyond what the wire carries (Limits.unbounded). PROTO_BAD_CONFIG for
   a configuration the reference's DeviceConfig refuses, a FIFO beyond PROTO_SESSION_FIFO, no `send`,
   or limits that are empty, of another joint count or hold a no-value code. */
proto_status proto_session_init(proto_session *s, const proto_session_config *config,
                                const proto_joint_info *joint_info, const proto_session_hooks *hooks);
/* service(tick) in three parts: start, every message received in order, finish (the watchdogs, the
   heartbeat and with it an ack, an ack if setpoints arrived or were applied). */
void proto_session_start_service(proto_session *s, uint32_t tick);
void proto_session_handle(proto_session *s, const proto_message *m);
void proto_session_finish_service(proto_session *s);
void proto_session_service(proto_session *s, uint32_t tick, const proto_message *received, size_t count);
/* Take the setpoints due at `tick` (target tick <= tick), in order, copying at most `capacity` of
   them to `due` (NULL: none); returns how many were taken. If that empties the FIFO the stream has
   run dry: HOLDING, on_end with the last, and StreamEnd. */
size_t proto_session_take_due(proto_session *s, uint32_t tick, proto_setpoint *due, size_t capacity);
/* Latch a fault (drop the FIFO, hold, refuse setpoints until CLEAR_FAULT, report it once);
   PROTO_BAD_FAULT for a code that never latches. */
proto_status proto_session_latch(proto_session *s, uint8_t code, uint16_t detail);
uint16_t proto_session_credit_limit(const proto_session *s);
/* The next setpoint in the FIFO, or NULL. */
const proto_setpoint *proto_session_peek(const proto_session *s);
/* The tick at whose service the watchdog latches unless the host is heard from: false unless streaming. */
bool proto_session_watchdog_deadline(const proto_session *s, uint32_t *deadline);
/* The JointInfo of a device without limits of its own (Limits.unbounded(joints).to_joint_info()). */
void proto_joint_info_unbounded(uint8_t joints, proto_joint_info *out);

#endif /* ARMSIM_PROTOCOL_H */
