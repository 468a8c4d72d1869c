/*
 * The control interrupt and its reference generator: see control.h; the Python model,
 * firmware_sim/firmware/controller.py, is the specification, statement for statement.
 *
 * Bounds. Every value Python leaves unbounded is carried here in int64_t, and each comment "|x| <= B"
 * is the bound that keeps it there, from these ranges:
 *   - state and setpoint fields are int32 (controller.Reference.push saturates into them, and every
 *     result that is stored is saturated or proven to lie between two stored values);
 *   - sines and cosines lie within ±2^30 (fw_sin_q30), so |fw_mul(K, x, 30)| <= |K| for |x| <= 2^30;
 *   - the constants are inside the ranges of fw_constants_check, which names the bound each needs.
 * tests/test_firmware_c.py holds the ranges for every actuator preset and runs the ISR at their ends.
 */
#include "control.h"

#include "fw_fixed.h"

#define RATE_MIN 100
#define RATE_MAX 20000
#define LATE_PRODUCT_MAX (INT64_C(1) << 40)

enum fw_constants_error fw_constants_check(const struct fw_constants *k)
{
    int64_t arm;

    if (k->rate_hz < RATE_MIN || k->rate_hz > RATE_MAX) {
        return FW_BAD_RATE;
    }
    if (k->position_shift < 0 || k->position_shift > 31) {
        return FW_BAD_POSITION_SHIFT;
    }
    if (k->vel_filter_shift < 0 || k->vel_filter_shift > 15) {
        return FW_BAD_FILTER_SHIFT;
    }
    if (k->hold_decel_q16_per_tick < 0 || (int64_t)k->hold_decel_q16_per_tick * k->rate_hz > INT32_MAX) {
        return FW_BAD_HOLD_DECEL;
    }
    if (k->current_limit_q24 < 0 || k->max_duty_q15 < 0) {
        return FW_BAD_LIMITS;
    }
    /* each |term| <= 2^31: the sums fit easily */
    arm = (k->ml1sq_q34 < 0 ? -(int64_t)k->ml1sq_q34 : k->ml1sq_q34) +
          2 * (k->m2l1l2_q34 < 0 ? -(int64_t)k->m2l1l2_q34 : k->m2l1l2_q34) +
          (k->m2l2sq_q34 < 0 ? -(int64_t)k->m2l2sq_q34 : k->m2l2sq_q34);
    if (arm > INT32_MAX) { /* then A + |rotor| <= (2^31 - 1) + 2^31 < 2^32 too: rotor is an int32 */
        return FW_BAD_ARM_INERTIA;
    }
    if (k->wire.angle_per_rad < 1 || k->wire.velocity_per_rad_s < 1 || k->wire.torque_per_nm < 1) {
        return FW_BAD_WIRE_SCALE;
    }
    return FW_CONSTANTS_OK;
}

const char *fw_constants_error_text(enum fw_constants_error e)
{
    switch (e) {
    case FW_CONSTANTS_OK:
        return "ok";
    case FW_BAD_RATE:
        return "rate_hz must be 100..20000";
    case FW_BAD_POSITION_SHIFT:
        return "position_shift must be 0..31";
    case FW_BAD_FILTER_SHIFT:
        return "vel_filter_shift must be 0..15";
    case FW_BAD_HOLD_DECEL:
        return "hold_decel_q16_per_tick must be >= 0 and, times rate_hz, fit 32 bits (a hold "
               "deceleration up to 32768 rad/s^2)";
    case FW_BAD_LIMITS:
        return "current_limit_q24 and max_duty_q15 must be >= 0";
    case FW_BAD_ARM_INERTIA:
        return "|ml1sq_q34| + 2|m2l1l2_q34| + |m2l2sq_q34| must be below 2^31 (0.125 kg m^2)";
    case FW_BAD_WIRE_SCALE:
        return "every wire scale must be at least 1 count per unit";
    }
    return "unknown";
}

const char *fw_status_text(enum fw_status s)
{
    switch (s) {
    case FW_OK:
        return "ok";
    case FW_QUEUE_FULL:
        return "the reference's setpoint queue is full";
    case FW_TICK_BACKWARDS:
        return "a tick before the last one the reference was updated to";
    case FW_TICK_RANGE:
        return "a tick outside [-2^62, 2^62)";
    }
    return "unknown";
}

/* --- setpoints from the wire ------------------------------------------------------------------------ */

int64_t fw_wire_to_q(int32_t raw, unsigned bits, int32_t counts_per_unit)
{
    /* raw · 2^bits, a multiplication (raw may be negative): |.| < 2^31 · 2^31 = 2^62 */
    return fw_div((int64_t)raw * (INT64_C(1) << bits), counts_per_unit);
}

void fw_setpoint_from_wire(const struct fw_wire_scales *w, int64_t target_tick,
                           const int32_t position_urad[FW_JOINTS], const int32_t velocity_mrad_s[FW_JOINTS],
                           const int32_t torque_1e5_nm[FW_JOINTS], struct fw_setpoint *out)
{
    int j;

    out->target_tick = target_tick;
    for (j = 0; j < FW_JOINTS; ++j) {
        out->position_q28[j] = fw_sat32(fw_wire_to_q(position_urad[j], 28, w->angle_per_rad));
        out->velocity_q16[j] = fw_sat32(fw_wire_to_q(velocity_mrad_s[j], 16, w->velocity_per_rad_s));
        out->torque_q28[j] = fw_sat32(fw_wire_to_q(torque_1e5_nm[j], 28, w->torque_per_nm));
    }
}

/* --- the reference ---------------------------------------------------------------------------------- */

static bool tick_in_range(int64_t tick)
{
    return tick >= -FW_TICK_LIMIT && tick < FW_TICK_LIMIT;
}

void fw_reference_init(struct fw_reference *r, const struct fw_constants *k)
{
    int j;

    r->k = k;
    r->head = 0;
    r->count = 0;
    r->has_previous = false;
    r->holding = true;
    r->tick = -FW_TICK_LIMIT;
    for (j = 0; j < FW_JOINTS; ++j) {
        r->position_q28[j] = 0;
        r->velocity_q16[j] = 0;
        r->acceleration_q16[j] = 0;
        r->torque_q28[j] = 0;
    }
}

void fw_reference_start_at(struct fw_reference *r, const int32_t position_q28[FW_JOINTS])
{
    int j;

    for (j = 0; j < FW_JOINTS; ++j) {
        r->position_q28[j] = position_q28[j];
        r->velocity_q16[j] = 0;
        r->acceleration_q16[j] = 0;
        r->torque_q28[j] = 0;
    }
    r->head = 0;
    r->count = 0;
    r->has_previous = false;
    r->holding = true;
}

enum fw_status fw_reference_push(struct fw_reference *r, const struct fw_setpoint *sp)
{
    if (r->count >= FW_QUEUE_CAPACITY) {
        return FW_QUEUE_FULL;
    }
    if (!tick_in_range(sp->target_tick)) {
        return FW_TICK_RANGE;
    }
    r->queue[(r->head + r->count) % FW_QUEUE_CAPACITY] = *sp;
    r->count += 1;
    r->holding = false;
    return FW_OK;
}

void fw_reference_hold(struct fw_reference *r)
{
    int j;

    r->head = 0;
    r->count = 0;
    r->has_previous = false;
    r->holding = true;
    for (j = 0; j < FW_JOINTS; ++j) {
        r->torque_q28[j] = 0;
    }
}

uint32_t fw_reference_due(const struct fw_reference *r, int64_t tick)
{
    uint32_t n = 0;

    while (n < r->count && r->queue[(r->head + n) % FW_QUEUE_CAPACITY].target_tick <= tick) {
        ++n;
    }
    return n;
}

const struct fw_setpoint *fw_reference_queued(const struct fw_reference *r, uint32_t i)
{
    return &r->queue[(r->head + i) % FW_QUEUE_CAPACITY];
}

static void decelerate(struct fw_reference *r)
{
    const int32_t step = r->k->hold_decel_q16_per_tick; /* >= 0 */
    const int32_t rate = r->k->rate_hz;
    int j;

    for (j = 0; j < FW_JOINTS; ++j) {
        int32_t v = r->velocity_q16[j];
        if (v > step) { /* step >= 0: v - step lies in (0, v) */
            r->velocity_q16[j] = v - step;
            r->acceleration_q16[j] = (int32_t)(-(int64_t)step * rate); /* |.| <= INT32_MAX: checked */
        } else if (v < -step) {
            r->velocity_q16[j] = v + step;
            r->acceleration_q16[j] = (int32_t)((int64_t)step * rate);
        } else {
            r->velocity_q16[j] = 0;
            r->acceleration_q16[j] = 0;
        }
        /* velocity << 12 as a product: |.| < 2^43; at rest (holding, the usual idle) the 64-bit
         * division of 0 is skipped: it gives 0 */
        if (r->velocity_q16[j] != 0) {
            r->position_q28[j] =
                fw_sat32(r->position_q28[j] + fw_div((int64_t)r->velocity_q16[j] * 4096, rate));
        }
    }
}

/* sat32(p0 + trunc(v0·late·2^12 / rate)) for late >= 0, where Python's product is unbounded: while
 * |v0·late| <= 2^40 it is formed exactly (·2^12 < 2^52); beyond, the term exceeds 2^52 / 20000 > 2^37
 * in magnitude and saturates the sum from any int32 p0, the way v0 points. */
static int32_t extrapolate(int32_t p0, int32_t v0, int64_t late, int32_t rate)
{
    int64_t x;

    if (v0 == 0 || late == 0) {
        return p0;
    }
    if (late <= INT32_MAX) {
        x = (int64_t)v0 * late; /* |.| <= 2^31 · (2^31 - 1) < 2^62 */
        if (x > LATE_PRODUCT_MAX || x < -LATE_PRODUCT_MAX) {
            return v0 > 0 ? INT32_MAX : INT32_MIN;
        }
    } else {
        uint64_t magnitude = v0 < 0 ? (uint64_t)(-(int64_t)v0) : (uint64_t)v0;
        if (magnitude > (uint64_t)LATE_PRODUCT_MAX / (uint64_t)late) { /* then |v0·late| > 2^40 */
            return v0 > 0 ? INT32_MAX : INT32_MIN;
        }
        x = v0 * late; /* |.| <= 2^40 */
    }
    return fw_sat32(p0 + fw_div(x * 4096, rate)); /* |x · 4096| <= 2^52 */
}

enum fw_status fw_reference_update(struct fw_reference *r, int64_t tick)
{
    const struct fw_setpoint *prev;
    const int32_t rate = r->k->rate_hz;
    int j;

    if (tick < r->tick) {
        return FW_TICK_BACKWARDS;
    }
    if (tick >= FW_TICK_LIMIT) {
        return FW_TICK_RANGE;
    }
    r->tick = tick;
    if (r->holding) {
        decelerate(r);
        return FW_OK;
    }
    while (r->count > 0 && r->queue[r->head].target_tick <= tick) {
        r->previous = r->queue[r->head];
        r->has_previous = true;
        r->head = (r->head + 1u) % FW_QUEUE_CAPACITY;
        r->count -= 1u;
    }
    if (!r->has_previous) { /* the first setpoint is still ahead: go there from where the reference is */
        if (r->count == 0) {
            decelerate(r);
            return FW_OK;
        }
        r->previous.target_tick = tick - 1; /* >= -2^62 - 1 */
        for (j = 0; j < FW_JOINTS; ++j) {
            r->previous.position_q28[j] = r->position_q28[j];
            r->previous.velocity_q16[j] = r->velocity_q16[j];
            r->previous.torque_q28[j] = 0;
        }
        r->has_previous = true;
    }
    prev = &r->previous;
    if (r->count > 0) {
        /* Ticks never go back, so t0 <= tick < t1: the previous setpoint was taken at or before this
         * tick (or made at tick - 1), the next one is still ahead. So 0 <= done < span, both < 2^63,
         * and each interpolated value lies between its two int32 ends. */
        const struct fw_setpoint *next = &r->queue[r->head];
        int64_t span = next->target_tick - prev->target_tick;
        int64_t done = tick - prev->target_tick;
        for (j = 0; j < FW_JOINTS; ++j) {
            int64_t dp = (int64_t)next->position_q28[j] - prev->position_q28[j]; /* |.| < 2^32 */
            int64_t dv = (int64_t)next->velocity_q16[j] - prev->velocity_q16[j]; /* |.| < 2^32 */
            r->position_q28[j] = (int32_t)(prev->position_q28[j] + fw_muldiv(dp, done, span));
            r->velocity_q16[j] = (int32_t)(prev->velocity_q16[j] + fw_muldiv(dv, done, span));
            r->acceleration_q16[j] = fw_sat32(fw_div(dv * rate, span)); /* |dv · rate| < 2^32 · 2^15 */
            r->torque_q28[j] = prev->torque_q28[j];
        }
    } else { /* late: extrapolate by the last velocity; late = tick - t0 >= 0 */
        int64_t late = tick - prev->target_tick;
        for (j = 0; j < FW_JOINTS; ++j) {
            r->position_q28[j] = extrapolate(prev->position_q28[j], prev->velocity_q16[j], late, rate);
            r->velocity_q16[j] = prev->velocity_q16[j];
            r->acceleration_q16[j] = 0;
            r->torque_q28[j] = prev->torque_q28[j];
        }
    }
    return FW_OK;
}

/* --- the controller --------------------------------------------------------------------------------- */

void fw_controller_init(struct fw_controller *c, const struct fw_constants *k)
{
    int j;

    c->k = k;
    for (j = 0; j < FW_JOINTS; ++j) {
        c->counts[j] = 0;
        c->position_q28[j] = 0;
        c->velocity_q16[j] = 0;
        c->velocity_q24[j] = 0;
        c->torque_q28[j] = 0;
        c->current_q24[j] = 0;
        c->duty_q15[j] = 0;
    }
    c->saturated = 0;
}

static int32_t angle_of(const struct fw_constants *k, int32_t counts)
{
    /* |counts · rad_per_count| <= 2^62; position_shift in 0..31 */
    return fw_sat32(fw_asr64((int64_t)counts * k->rad_per_count_qn, (unsigned)k->position_shift));
}

void fw_controller_prime(struct fw_controller *c, const int32_t counts[FW_JOINTS])
{
    int j;

    for (j = 0; j < FW_JOINTS; ++j) {
        c->counts[j] = counts[j];
        c->position_q28[j] = angle_of(c->k, counts[j]);
        c->velocity_q24[j] = 0;
        c->velocity_q16[j] = 0;
    }
}

void fw_controller_sense(struct fw_controller *c, const int32_t counts[FW_JOINTS],
                         const int32_t *acceleration_q16)
{
    const struct fw_constants *k = c->k;
    const unsigned shift = (unsigned)k->vel_filter_shift;        /* 0..15 */
    const int64_t lag_half_ticks = (INT64_C(2) << shift) - 1;    /* < 2^17 */
    int j;

    for (j = 0; j < FW_JOINTS; ++j) {
        int32_t step = fw_wrap32((int64_t)counts[j] - c->counts[j]);
        int32_t f = c->velocity_q24[j];
        int32_t v;
        c->counts[j] = counts[j];
        c->position_q28[j] = angle_of(k, counts[j]);
        /* |sat32(.) - f| < 2^32, and f plus its floor shift < 2^33 */
        f = fw_sat32(f + fw_asr64((int64_t)fw_sat32((int64_t)step * k->vel_per_count_q24) - f, shift));
        c->velocity_q24[j] = f;
        v = (int32_t)fw_asr64(f, 8);
        /* |acceleration · lag| < 2^31 · 2^17; 2·rate >= 200; none to make up at 0 (holding, cruising) */
        if (acceleration_q16 != NULL && acceleration_q16[j] != 0) {
            v = fw_sat32(v + fw_div((int64_t)acceleration_q16[j] * lag_half_ticks, 2 * (int64_t)k->rate_hz));
        }
        c->velocity_q16[j] = v;
    }
}

void fw_controller_computed_torque(struct fw_controller *c, const struct fw_reference *r)
{
    const struct fw_constants *k = c->k;
    const int32_t *p = c->position_q28, *v = c->velocity_q16;
    const int64_t ml1sq = k->ml1sq_q34, m2l1l2 = k->m2l1l2_q34, m2l2sq = k->m2l2sq_q34, rotor = k->rotor_q34;
    int32_t a[FW_JOINTS];
    uint32_t t1, t2, t12;
    int32_t s1, c1, s2, c2, s12, c12, c1c12, c12s12;
    int64_t m00, m11, m12, m22, l1l2c2, cross, d00_1, d00_2, d12_2, d11_2;
    int32_t w00, w01, w02, w11, w12, w22;
    int64_t cor0, cor1, cor2, shoulder;
    int32_t elbow;
    int j;

    /* A = |ml1sq| + 2|m2l1l2| + |m2l2sq| < 2^31 (fw_constants_check), so A + |rotor| < 2^32. */
    for (j = 0; j < FW_JOINTS; ++j) {
        /* |kd · (q̇d − q̇)| <= 2^31 · (2^32 − 1) < 2^63, likewise kp; the sum of three int32 < 2^33 */
        a[j] = fw_sat32((int64_t)r->acceleration_q16[j] +
                        fw_mul(k->kd_q16, (int64_t)r->velocity_q16[j] - v[j], 16) +
                        fw_mul(k->kp_q16, (int64_t)r->position_q28[j] - p[j], 28));
    }
    t1 = fw_angle_to_turn(p[1], k->inv_2pi_q30);
    t2 = fw_angle_to_turn(p[2], k->inv_2pi_q30);
    t12 = t1 + t2; /* modulo 2^32 */
    s1 = fw_sin_q30(t1);
    c1 = fw_cos_q30(t1);
    s2 = fw_sin_q30(t2);
    c2 = fw_cos_q30(t2);
    s12 = fw_sin_q30(t12);
    c12 = fw_cos_q30(t12);
    /* mass matrix, Q34 */
    c1c12 = fw_mul(c1, c12, 30); /* within ±2^30 */
    m00 = (int64_t)fw_mul(ml1sq, fw_mul(c1, c1, 30), 30) + 2 * (int64_t)fw_mul(m2l1l2, c1c12, 30) +
          fw_mul(m2l2sq, fw_mul(c12, c12, 30), 30);
    m00 += rotor; /* |m00| <= A + |rotor| < 2^32 */
    l1l2c2 = fw_mul(m2l1l2, c2, 30);      /* |.| <= |m2l1l2| */
    m11 = ml1sq + m2l2sq + 2 * l1l2c2 + rotor; /* <= A + |rotor| < 2^32 */
    m12 = m2l2sq + l1l2c2;                     /* <= A */
    m22 = m2l2sq + rotor;                      /* <= A + |rotor| */
    /* Christoffel terms, Q34 */
    cross = (int64_t)fw_mul(c1, s12, 30) + fw_mul(c12, s1, 30); /* |.| <= 2^31 */
    c12s12 = fw_mul(c12, s12, 30);
    /* |m2l1l2 · cross| <= 2^62; the sum <= |ml1sq| + 2|m2l1l2| + |m2l2sq| = A: |d00_1| <= 2A < 2^32 */
    d00_1 = -2 * ((int64_t)fw_mul(ml1sq, fw_mul(s1, c1, 30), 30) + fw_mul(m2l1l2, cross, 30) +
                  fw_mul(m2l2sq, c12s12, 30));
    d00_2 = -2 * ((int64_t)fw_mul(m2l1l2, fw_mul(c1, s12, 30), 30) + fw_mul(m2l2sq, c12s12, 30)); /* <= 2A */
    d12_2 = -(int64_t)fw_mul(m2l1l2, s2, 30); /* |.| <= |m2l1l2| <= A / 2 (a negated int32 may be 2^31) */
    d11_2 = 2 * d12_2;                        /* <= A */
    /* velocity products, Q16 */
    w00 = fw_mul(v[0], v[0], 16);
    w01 = fw_mul(v[0], v[1], 16);
    w02 = fw_mul(v[0], v[2], 16);
    w11 = fw_mul(v[1], v[1], 16);
    w12 = fw_mul(v[1], v[2], 16);
    w22 = fw_mul(v[2], v[2], 16);
    /* each product |d · w| <= 2A · 2^31 < 2^63; each sum of up to three int32 (negated) <= 3 · 2^31 */
    cor0 = (int64_t)fw_mul(d00_1, w01, 22) + fw_mul(d00_2, w02, 22);
    cor1 = -(int64_t)fw_mul(d00_1, w00, 23) + fw_mul(d11_2, w12, 22) + fw_mul(d12_2, w22, 22);
    cor2 = -(int64_t)fw_mul(d00_2, w00, 23) - (int64_t)fw_mul(d11_2, w11, 23);
    /* gravity, Q28 */
    elbow = fw_mul(k->g_elbow_q28, c12, 30);
    shoulder = (int64_t)fw_mul(k->g_shoulder_q28, c1, 30) + elbow; /* <= 2^32 */
    /* |m · a| <= (A + |rotor|) · 2^31 < 2^63; each sum of int32 terms < 2^35 */
    c->torque_q28[0] = fw_sat32((int64_t)fw_mul(m00, a[0], 22) + cor0 + r->torque_q28[0]);
    c->torque_q28[1] = fw_sat32((int64_t)fw_mul(m11, a[1], 22) + fw_mul(m12, a[2], 22) + cor1 + shoulder +
                                r->torque_q28[1]);
    c->torque_q28[2] = fw_sat32((int64_t)fw_mul(m12, a[1], 22) + fw_mul(m22, a[2], 22) + cor2 + elbow +
                                r->torque_q28[2]);
}

/* controller.backdrive_blend_q16: tanh(v/eps) in Q16 for a back-driving speed 0 <= v < BLEND_SPAN·eps
 * (Q16 rad/s, eps > 0), the [7/6] Pade approximant of Lambert's continued fraction. v < 2^31 and
 * v/eps < 5: x = v·2^16/eps < 5·2^16 (v·2^16 < 2^47), so x^2 < 25·2^16, x^4 < 625·2^16, x^6 < 2^30
 * (no fw_mul saturates), the numerator x·(...) < 2^19 · 2^36 = 2^55 and the denominator > 0. */
#define BLEND_SPAN 5
static int32_t backdrive_blend_q16(int64_t speed_q16, int64_t eps_q16)
{
    const int64_t one = INT64_C(1) << 16;
    const int64_t x = fw_div(speed_q16 * one, eps_q16);
    const int64_t x2 = fw_mul(x, x, 16);
    const int64_t x4 = fw_mul(x2, x2, 16);
    const int64_t x6 = fw_mul(x4, x2, 16);
    const int64_t num = x * (135135 * one + 17325 * x2 + 378 * x4 + x6);
    const int64_t den = 135135 * one + 62370 * x2 + 3150 * x4 + 28 * x6;
    return (int32_t)fw_div(num, den); /* <= 2^16: tanh < 1 */
}

void fw_controller_drive(struct fw_controller *c, const int32_t tau_q28[FW_JOINTS],
                         const int32_t motion_q16[FW_JOINTS])
{
    const struct fw_constants *k = c->k;
    const int64_t limit = k->current_limit_q24, max_duty = k->max_duty_q15; /* >= 0 */
    const int64_t eps = k->gearbox_speed_q16;
    const int64_t a0 = k->amp_per_nm_q16, a1 = k->amp_per_nm_backdriven_q16;
    uint32_t saturated = 0;
    int j;

    for (j = 0; j < FW_JOINTS; ++j) {
        const int32_t t = tau_q28[j];
        const int64_t w = motion_q16[j];
        const int64_t against = t > 0 ? -w : t < 0 ? w : 0; /* the load back-drives at this speed */
        int32_t i;
        int64_t volts;
        int32_t duty;
        if (against <= 0) {
            i = fw_mul(t, a0, 20);
        } else if (eps > 0 && against < BLEND_SPAN * eps) {
            /* b <= 2^16: |(a0 - a1)·b| < 2^48; |a1·2^30| < 2^61; the ratio saturated to int32, so
             * |i0 · ratio| < 2^62 */
            const int64_t b = backdrive_blend_q16(against, eps);
            const int32_t ratio = fw_sat32(fw_div(a1 * (INT64_C(1) << 30), a1 + fw_mul(a0 - a1, b, 16)));
            i = fw_mul(fw_mul(t, a0, 20), ratio, 30);
        } else {
            i = fw_mul(t, a1, 20);
        }
        if (i > limit || i < -limit) {
            i = (int32_t)(i > 0 ? limit : -limit);
            saturated |= 1u << j;
        }
        volts = (int64_t)fw_mul(i, k->ohm_q16, 16) + fw_mul(c->velocity_q16[j], k->volt_per_rad_s_q16, 8);
        duty = fw_mul(fw_sat32(volts), k->inv_supply_q16, 25); /* volts: two int32, < 2^32 */
        if (duty > max_duty || duty < -max_duty) {
            duty = (int32_t)(duty > 0 ? max_duty : -max_duty);
            saturated |= 1u << j;
        }
        c->current_q24[j] = i;
        c->duty_q15[j] = duty;
    }
    c->saturated = saturated;
}

enum fw_status fw_controller_isr(struct fw_controller *c, const int32_t counts[FW_JOINTS],
                                 struct fw_reference *r, int64_t tick)
{
    enum fw_status status;
    int j;

    if (r == NULL) {
        fw_controller_sense(c, counts, NULL);
        for (j = 0; j < FW_JOINTS; ++j) {
            c->duty_q15[j] = 0;
            c->current_q24[j] = 0;
            c->torque_q28[j] = 0;
        }
        return FW_OK;
    }
    status = fw_reference_update(r, tick);
    if (status != FW_OK) {
        return status;
    }
    fw_controller_sense(c, counts, r->acceleration_q16);
    fw_controller_computed_torque(c, r);
    fw_controller_drive(c, c->torque_q28, r->velocity_q16);
    return FW_OK;
}
