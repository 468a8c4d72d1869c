/*
 * The control interrupt and its reference generator in C99: firmware_sim/firmware/controller.py bit
 * for bit, held to it every tick by tests/test_firmware_c.py (the Python model is the specification;
 * its docstrings explain the law, the filter and the interpolation, and are not repeated here).
 *
 * Freestanding: no heap, no floating point, no libc (stdint.h, stddef.h, stdbool.h). All state is in
 * the structs below, which the caller owns (statically) and passes by pointer; the constants are a
 * struct fw_constants the caller fills, from the generated fw_constants_default.h on the MCU
 * (FW_CONSTANTS_DEFAULT_INIT) or from constants.py at run time in the rig. Joint order: θ0 (base
 * yaw), θ1 (shoulder), θ2 (elbow). Q formats as in firmware_sim/firmware/constants.py.
 *
 * Use, per tick, on a board:
 *
 *     static struct fw_controller ctl;  static struct fw_reference ref;
 *     fw_controller_init(&ctl, &k);  fw_reference_init(&ref, &k);       (k checked: fw_constants_check)
 *     fw_controller_prime(&ctl, counts);  fw_reference_start_at(&ref, ctl.position_q28);
 *     ... each accepted setpoint:  fw_setpoint_from_wire(&k.wire, ..., &sp);  fw_reference_push(&ref, &sp);
 *     ... each timer tick:         fw_controller_isr(&ctl, counts, enabled ? &ref : NULL, tick);
 *                                   PWM <- ctl.duty_q15
 *     ... stop, fault, new session: fw_reference_hold(&ref)
 *
 * Ticks are int64_t: the ISR's tick counter, which never goes back and stays within
 * [-FW_TICK_LIMIT, FW_TICK_LIMIT) (a 1 kHz counter from 0 reaches 2^62 in 1.46e8 years); a setpoint's
 * target tick is the wire's uint32_t, or anything in that range. Calls that break either rule are
 * refused with a status and change nothing.
 */
#ifndef FW_CONTROL_H
#define FW_CONTROL_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define FW_JOINTS 3
/* Setpoints the reference holds: the device endpoint's FIFO depth (protocol.session.DeviceConfig's
 * fifo_depth). Every setpoint the reference holds is one the FIFO holds, so the endpoint's own
 * FIFO_OVERFLOW refusal keeps it from filling; a push beyond it is refused (FW_QUEUE_FULL). */
#define FW_QUEUE_CAPACITY 32
#define FW_TICK_LIMIT (INT64_C(1) << 62)

enum fw_status {
    FW_OK = 0,
    FW_QUEUE_FULL = 1,      /* fw_reference_push: FW_QUEUE_CAPACITY setpoints are queued */
    FW_TICK_BACKWARDS = 2,  /* fw_reference_update: a tick before the last one updated to */
    FW_TICK_RANGE = 3       /* a tick or target tick outside [-FW_TICK_LIMIT, FW_TICK_LIMIT) */
};

/* The protocol's wire scales (counts per unit: protocol.messages ANGLE, VELOCITY, TORQUE). */
struct fw_wire_scales {
    int32_t angle_per_rad;     /* 1 µrad: 1000000 */
    int32_t velocity_per_rad_s;
    int32_t torque_per_nm;
};

/* constants.FirmwareConstants, field for field (the ISR reads the first block; the limits are the
 * endpoint's), and the wire scales. */
struct fw_constants {
    int32_t rate_hz;
    int32_t kp_q16;
    int32_t kd_q16;
    int32_t m1l1sq_q34;
    int32_t ml1sq_q34;
    int32_t m2l1l2_q34;
    int32_t m2l2sq_q34;
    int32_t rotor_q34;
    int32_t g_shoulder_q28;
    int32_t g_elbow_q28;
    int32_t inv_2pi_q30;
    int32_t rad_per_count_qn;
    int32_t position_shift;
    int32_t vel_per_count_q24;
    int32_t vel_filter_shift;
    int32_t current_per_adc_q24;
    int32_t amp_per_nm_q16;
    int32_t amp_per_nm_backdriven_q16;
    int32_t gearbox_speed_q16; /* epsilon: the drive blends its two gearbox forms over it (tanh) */
    int32_t ohm_q16;
    int32_t volt_per_rad_s_q16;
    int32_t inv_supply_q16;
    int32_t max_duty_q15;
    int32_t current_limit_q24;
    int32_t position_min_wire[FW_JOINTS];
    int32_t position_max_wire[FW_JOINTS];
    int32_t position_tolerance_wire;
    int32_t velocity_limit_wire;
    int32_t hold_decel_q16_per_tick;
    struct fw_wire_scales wire;
};

/* Why fw_constants_check refused a set of constants: the first range it found broken. Each range is
 * one the proofs of the bounds in control.c rely on; constants.build_constants' results for every
 * actuator preset of the robot file are inside all of them (tests/test_firmware_c.py). */
enum fw_constants_error {
    FW_CONSTANTS_OK = 0,
    FW_BAD_RATE,            /* rate_hz in 100..20000 */
    FW_BAD_POSITION_SHIFT,  /* position_shift in 0..31 */
    FW_BAD_FILTER_SHIFT,    /* vel_filter_shift in 0..15 */
    FW_BAD_HOLD_DECEL,      /* 0 <= hold_decel_q16_per_tick, and · rate_hz <= INT32_MAX */
    FW_BAD_LIMITS,          /* current_limit_q24 >= 0 and max_duty_q15 >= 0 */
    FW_BAD_ARM_INERTIA,     /* |ml1sq| + 2|m2l1l2| + |m2l2sq| < 2^31, so that with |rotor| <= 2^31 the
                               sum + |rotor| < 2^32 */
    FW_BAD_WIRE_SCALE       /* every wire scale >= 1 */
};

enum fw_constants_error fw_constants_check(const struct fw_constants *k);
const char *fw_constants_error_text(enum fw_constants_error e);
const char *fw_status_text(enum fw_status s);

/* A setpoint in firmware units (controller.FixedSetpoint). */
struct fw_setpoint {
    int64_t target_tick;
    int32_t position_q28[FW_JOINTS];
    int32_t velocity_q16[FW_JOINTS];
    int32_t torque_q28[FW_JOINTS];
};

/* A setpoint's wire counts in firmware units, truncated toward zero and saturated to the firmware's
 * words (±8 rad: beyond every joint limit; the velocity and torque fields cannot reach theirs):
 * controller.from_wire, as controller.Reference.push takes it. */
void fw_setpoint_from_wire(const struct fw_wire_scales *w, int64_t target_tick,
                           const int32_t position_urad[FW_JOINTS], const int32_t velocity_mrad_s[FW_JOINTS],
                           const int32_t torque_1e5_nm[FW_JOINTS], struct fw_setpoint *out);
/* One wire count in Q`bits`, exact (controller.from_wire's field): |raw| < 2^31, bits <= 31. */
int64_t fw_wire_to_q(int32_t raw, unsigned bits, int32_t counts_per_unit);

/* controller.Reference. */
struct fw_reference {
    const struct fw_constants *k;
    struct fw_setpoint queue[FW_QUEUE_CAPACITY]; /* a ring: queue[head] is the oldest */
    uint32_t head;
    uint32_t count;
    struct fw_setpoint previous; /* valid while has_previous */
    bool has_previous;
    bool holding;
    int64_t tick; /* the last tick updated to (-FW_TICK_LIMIT before the first) */
    int32_t position_q28[FW_JOINTS];
    int32_t velocity_q16[FW_JOINTS];
    int32_t acceleration_q16[FW_JOINTS];
    int32_t torque_q28[FW_JOINTS];
};

void fw_reference_init(struct fw_reference *r, const struct fw_constants *k);
void fw_reference_start_at(struct fw_reference *r, const int32_t position_q28[FW_JOINTS]);
enum fw_status fw_reference_push(struct fw_reference *r, const struct fw_setpoint *sp);
void fw_reference_hold(struct fw_reference *r);
enum fw_status fw_reference_update(struct fw_reference *r, int64_t tick);
/* How many queued setpoints fw_reference_update(r, tick) would take (their target tick <= tick). */
uint32_t fw_reference_due(const struct fw_reference *r, int64_t tick);
/* The i-th queued setpoint, oldest first (i < r->count). */
const struct fw_setpoint *fw_reference_queued(const struct fw_reference *r, uint32_t i);

/* controller.Controller. */
struct fw_controller {
    const struct fw_constants *k;
    int32_t counts[FW_JOINTS];
    int32_t position_q28[FW_JOINTS];
    int32_t velocity_q16[FW_JOINTS];
    int32_t velocity_q24[FW_JOINTS]; /* the filter's state */
    int32_t torque_q28[FW_JOINTS];
    int32_t current_q24[FW_JOINTS]; /* commanded */
    int32_t duty_q15[FW_JOINTS];
    uint32_t saturated; /* bit j: joint j hit its current or duty limit this tick */
};

void fw_controller_init(struct fw_controller *c, const struct fw_constants *k);
void fw_controller_prime(struct fw_controller *c, const int32_t counts[FW_JOINTS]);
/* acceleration_q16: the reference's, or NULL. */
void fw_controller_sense(struct fw_controller *c, const int32_t counts[FW_JOINTS],
                         const int32_t *acceleration_q16);
void fw_controller_computed_torque(struct fw_controller *c, const struct fw_reference *r);
void fw_controller_drive(struct fw_controller *c, const int32_t tau_q28[FW_JOINTS],
                         const int32_t motion_q16[FW_JOINTS]);
/* One control tick (controller.Controller.isr); r NULL: outputs off. The duties are in c->duty_q15.
 * A tick fw_reference_update refuses is refused here, before anything changes. */
enum fw_status fw_controller_isr(struct fw_controller *c, const int32_t counts[FW_JOINTS],
                                 struct fw_reference *r, int64_t tick);

#endif
