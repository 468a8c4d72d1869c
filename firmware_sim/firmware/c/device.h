/*
 * The device firmware put together: the control interrupt (control.h) and the device's side of the
 * protocol (protocol.h) behind a small hardware abstraction. What the rig's Python model does around
 * its firmware and its link (firmware_sim/rig.py's Rig with protocol.session.DeviceEndpoint and the
 * device's SerialTransport or CanTransport, each with its ReceiveBudget) is done here, byte for byte:
 * tests/test_firmware_c_device.py holds the two to each other every tick.
 *
 * The hardware abstraction, per control tick:
 *
 *     fw_device_isr(&dev, encoder_counts)          the timer interrupt: PWM duties in dev.controller
 *     ... the tick's analyzer readings (counts) -> fw_device_analyzer(&dev, &reading)
 *     ... bytes the UART received since the last look -> fw_device_receive(&dev, bytes, n)
 *         or each CAN frame the controller's FIFO holds, at most config.rx_per_tick of them
 *         -> fw_device_receive_can(&dev, &frame)
 *     fw_device_main_loop(&dev, adc_counts, can_dropped)  the link, the session, telemetry
 *     ... then send what fw_device_tx_frame / fw_device_tx_can hold, and fw_device_tx_clear
 *
 * The tick counts from 0 at fw_device_init, one per fw_device_isr; fw_device_main_loop belongs to
 * the tick of the ISR before it. Freestanding C99: no heap, no floating point, no libc.
 */
#ifndef FW_DEVICE_H
#define FW_DEVICE_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#include "control.h"
#include "protocol.h"

#define FW_DEVICE_RX_CAPACITY 4096u /* the UART receive ring, bytes (ReceiveBudget.serial's) */
#define FW_DEVICE_RX_CAN 64u        /* CAN frames taken in a tick, at most */
#define FW_DEVICE_TX_BYTES 8192u    /* serial bytes sent in a tick, at most */
#define FW_DEVICE_TX_FRAMES 128u    /* frames (serial) or CAN frames sent in a tick, at most */
#define FW_DEVICE_EVENTS 32u        /* events kept until read (fw_device_events_clear) */

enum fw_link { FW_LINK_SERIAL = 0, FW_LINK_CAN = 1 };

enum fw_device_status {
    FW_DEVICE_OK = 0,
    FW_DEVICE_BAD_CONFIG = 1, /* fw_device_init: a link, budget or scale outside its range */
    FW_DEVICE_TICK = 2,       /* the ISR refused the tick (FW_TICK_RANGE) */
    FW_DEVICE_TX_FULL = 3     /* more to send in one tick than the transmit buffer holds (counted) */
};

/* How the device is wired: its link and the scales of its telemetry. */
struct fw_device_config {
    uint8_t link;            /* enum fw_link */
    uint8_t node_id;         /* the link's node id: frames of others are counted, not handled */
    uint16_t seed;           /* the frame CRC's seed (proto_crc16_seed of the schema fingerprint) */
    uint16_t rx_per_tick;    /* bytes parsed (serial) or frames taken (CAN) per tick, >= 1 */
    uint16_t rx_capacity;    /* serial: the receive ring's bytes, rx_per_tick..FW_DEVICE_RX_CAPACITY */
    uint16_t telemetry_ticks; /* Telemetry when tick % telemetry_ticks == 0 (one main loop a tick), >= 1 */
    /* Telemetry's current: ADC count n is n * adc_range_counts / 2^adc_shift in CURRENT counts
       (0.1 mA), rounded half to even and saturated to +-32767: adc_range_counts = the ADC's range
       (A) in 0.1 mA, >= 1; adc_shift = its bits - 1, 1..30. */
    int32_t adc_range_counts;
    uint8_t adc_shift;
};

/* A reading of the power analyzer, in wire counts (protocol.messages.AnalyzerReading). */
struct fw_analyzer_counts {
    int32_t power;        /* µW; INT32_MIN: no value */
    int64_t energy;       /* µJ; INT64_MIN: no value */
    uint32_t power_range; /* µW */
    uint8_t flags;        /* PROTO_ANALYZER_* */
};

/* What the session's readable log records (proto_event), at the device's tick. */
struct fw_device_event {
    int64_t tick;
    uint8_t kind; /* enum proto_event */
    uint32_t a, b;
};

struct fw_device {
    struct fw_device_config config;
    struct fw_controller *controller; /* the caller's (statically allocated on a board) */
    struct fw_reference *reference;
    proto_session session;
    int64_t tick;       /* the tick of the last ISR (-1 before the first) */
    bool enabled;       /* the drive's outputs on (the brakes released) */
    uint8_t state_seen; /* the session's state at the last main loop */
    uint8_t saturated;  /* bit j: joint j saturated in a tick since the last Telemetry */
    int32_t power;      /* the last analyzer reading's power (µW), INT32_MIN before one */
    int64_t next_telemetry; /* the next tick with Telemetry (a multiple of telemetry_ticks) */
    /* receive */
    uint8_t rx[FW_DEVICE_RX_CAPACITY]; /* serial: a ring, rx[rx_head] the oldest byte */
    uint16_t rx_head;
    uint16_t rx_count;
    uint32_t rx_dropped; /* bytes the ring had no room for, since power-up (mod 2^32) */
    proto_can_frame rx_can[FW_DEVICE_RX_CAN];
    bool rx_can_other[FW_DEVICE_RX_CAN]; /* rx_can[i] is extended, remote or an error frame */
    uint16_t rx_can_count;
    proto_deframer deframer;
    proto_can_reassembler reassembler;
    uint32_t bad_messages; /* frames for this node whose message does not decode */
    uint32_t foreign;      /* frames or messages for other nodes, and CAN frames of other kinds */
    proto_status last_error;
    /* transmit: serial frames end to end in tx (frame i ends at tx_ends[i]), or CAN frames */
    uint8_t tx[FW_DEVICE_TX_BYTES];
    uint16_t tx_ends[FW_DEVICE_TX_FRAMES];
    proto_can_frame tx_can[FW_DEVICE_TX_FRAMES];
    uint16_t tx_frames;
    uint16_t tx_length;
    uint8_t can_tag; /* the tag of the last segmented transfer sent (CanTransport's, mod 4) */
    uint32_t tx_dropped; /* messages the transmit buffer had no room for (never, by its sizes) */
    struct fw_device_event events[FW_DEVICE_EVENTS]; /* since the last fw_device_events_clear */
    uint16_t event_count;
    uint32_t events_dropped; /* events beyond FW_DEVICE_EVENTS before a read */
};

/* Wire up `dev` with its controller and reference (initialised with the constants, primed on the
   encoders and started at the sensed position by the caller), the session's configuration and
   limits (protocol.h) and the link's. FW_DEVICE_BAD_CONFIG (changing nothing the caller sees) for a
   configuration outside its ranges or one proto_session_init refuses (then *session_status). */
enum fw_device_status fw_device_init(struct fw_device *dev, struct fw_controller *controller,
                                     struct fw_reference *reference, const proto_session_config *session,
                                     const proto_joint_info *joint_info, const struct fw_device_config *config,
                                     proto_status *session_status);

/* The control interrupt of the next tick: sense, the law, the drive (outputs off unless enabled and
   a session enabled them). The duties are in dev->controller->duty_q15. */
enum fw_device_status fw_device_isr(struct fw_device *dev, const int32_t counts[FW_JOINTS]);

/* A reading the analyzer gave during this tick: sent as AnalyzerReading, its power kept for
   Telemetry. */
void fw_device_analyzer(struct fw_device *dev, const struct fw_analyzer_counts *reading);

/* Bytes the UART received: into the ring, what it has no room for dropped and counted. */
void fw_device_receive(struct fw_device *dev, const uint8_t *data, size_t n);

/* A CAN frame received (`other`: extended, remote or an error frame); beyond FW_DEVICE_RX_CAN in a
   tick, dropped and counted. */
void fw_device_receive_can(struct fw_device *dev, const proto_can_frame *frame, bool other);

/* The main loop of this tick: parse what the link brought (at most rx_per_tick), the session's
   service, the drive's state, the setpoints due, and Telemetry when due (`adc_counts`: the current
   ADC's counts, read only then; `can_dropped`: frames the CAN controller dropped since power-up, for
   Telemetry's rx_dropped on a CAN link). */
void fw_device_main_loop(struct fw_device *dev, const int32_t adc_counts[FW_JOINTS], uint32_t can_dropped);

/* What to send: serial frame i (delimiters included), in order, i < dev->tx_frames. */
const uint8_t *fw_device_tx_frame(const struct fw_device *dev, uint16_t i, size_t *length);
/* Everything sent so far has gone out. */
void fw_device_tx_clear(struct fw_device *dev);
/* The events dev->events holds have been read. */
void fw_device_events_clear(struct fw_device *dev);

/* Telemetry's conversions (wire counts from firmware units), rounded half to even as the wire's
   encoder rounds: ANGLE (µrad) of a Q28 angle, VELOCITY (mrad/s) of a Q16 velocity (saturated to
   +-32767), CURRENT (0.1 mA) of an ADC count. */
int32_t fw_device_angle_counts(const struct fw_device *dev, int32_t position_q28);
int16_t fw_device_velocity_counts(const struct fw_device *dev, int32_t velocity_q16);
int16_t fw_device_current_counts(const struct fw_device *dev, int32_t adc);

#endif
