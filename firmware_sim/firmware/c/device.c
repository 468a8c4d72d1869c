/* The device firmware put together (device.h): the rig's Rig._main_loop, DeviceEndpoint's callbacks
 * and the device transports' receive budget and framing, in C99. */
#include "device.h"

#include "fw_fixed.h"

/* Rounding of x / 2^s, half to even (Python's round of the exact quotient), s in 1..62. */
static int64_t round_half_even_shift(int64_t x, unsigned s)
{
    int64_t q = fw_asr64(x, s);
    int64_t one = (int64_t)1 << s;
    int64_t r = x - q * one; /* 0 <= r < 2^s: |q * 2^s| <= |x| + 2^s */
    int64_t half = one / 2;
    if (r > half || (r == half && q % 2 != 0)) {
        q += 1;
    }
    return q;
}

static int16_t sat_wire16(int64_t x) /* a signed 16-bit wire field's range: -32768 means no value */
{
    return x > INT16_MAX ? INT16_MAX : x < -INT16_MAX ? (int16_t)-INT16_MAX : (int16_t)x;
}

int32_t fw_device_angle_counts(const struct fw_device *dev, int32_t position_q28)
{
    /* |p| < 2^31, angle_per_rad <= 2^31 (fw_constants_check: >= 1): |product| < 2^62 */
    return fw_sat32(round_half_even_shift((int64_t)position_q28 * dev->controller->k->wire.angle_per_rad, 28));
}

int16_t fw_device_velocity_counts(const struct fw_device *dev, int32_t velocity_q16)
{
    return sat_wire16(
        round_half_even_shift((int64_t)velocity_q16 * dev->controller->k->wire.velocity_per_rad_s, 16));
}

int16_t fw_device_current_counts(const struct fw_device *dev, int32_t adc)
{
    /* |adc| <= 2^31, adc_range_counts < 2^31: |product| < 2^62 */
    return sat_wire16(round_half_even_shift((int64_t)adc * dev->config.adc_range_counts, dev->config.adc_shift));
}

/* --- sending ------------------------------------------------------------------------------------ */

static void send_message(void *context, const proto_message *m)
{
    struct fw_device *dev = context;
    if (dev->config.link == FW_LINK_CAN) {
        proto_can_frame frames[PROTO_CAN_MAX_SEGMENTS];
        size_t count = 0;
        dev->can_tag = (uint8_t)((dev->can_tag + 1u) & 3u);
        if (proto_can_to_frames(m, dev->config.node_id, dev->config.seed, dev->can_tag, frames, &count) != PROTO_OK ||
            dev->tx_frames + count > FW_DEVICE_TX_FRAMES) {
            dev->tx_dropped += 1u;
            return;
        }
        for (size_t i = 0; i < count; i++) {
            dev->tx_can[dev->tx_frames++] = frames[i];
        }
        return;
    }
    uint8_t payload[PROTO_MAX_PAYLOAD];
    size_t length = 0, wire = 0;
    if (dev->tx_frames >= FW_DEVICE_TX_FRAMES ||
        proto_encode(m, payload, sizeof payload, &length) != PROTO_OK ||
        proto_encode_frame(m->id, dev->config.node_id, payload, length, dev->config.seed, dev->tx + dev->tx_length,
                           FW_DEVICE_TX_BYTES - dev->tx_length, &wire) != PROTO_OK) {
        dev->tx_dropped += 1u;
        return;
    }
    dev->tx_length = (uint16_t)(dev->tx_length + wire);
    dev->tx_ends[dev->tx_frames++] = dev->tx_length;
}

const uint8_t *fw_device_tx_frame(const struct fw_device *dev, uint16_t i, size_t *length)
{
    if (i >= dev->tx_frames || dev->config.link != FW_LINK_SERIAL) {
        *length = 0;
        return dev->tx;
    }
    uint16_t begin = i == 0 ? 0u : dev->tx_ends[i - 1u];
    *length = (size_t)(dev->tx_ends[i] - begin);
    return dev->tx + begin;
}

void fw_device_tx_clear(struct fw_device *dev)
{
    dev->tx_frames = 0;
    dev->tx_length = 0;
}

/* --- the session's callbacks (the rig's _accept, _hold, _end, _reference_rad) --------------------- */

static void start_at(struct fw_device *dev)
{
    fw_reference_start_at(dev->reference, dev->controller->position_q28);
}

static void on_accept(void *context, const proto_setpoint *sp)
{
    struct fw_device *dev = context;
    struct fw_setpoint fixed;
    int32_t velocity[FW_JOINTS], torque[FW_JOINTS];
    /* the target tick on the firmware's tick line: the endpoint's comparison, modulo 2^32 */
    uint32_t lead = sp->target_tick - (uint32_t)dev->tick; /* modulo 2^32: defined */
    int64_t signed_lead = lead <= (uint32_t)INT32_MAX ? (int64_t)lead : (int64_t)lead - ((int64_t)1 << 32);
    if (!dev->enabled) { /* accepted while the drive is still off: enable first */
        dev->enabled = true;
        start_at(dev);
    }
    for (unsigned j = 0; j < FW_JOINTS; j++) {
        velocity[j] = sp->velocity[j];
        torque[j] = sp->torque[j];
    }
    fw_setpoint_from_wire(&dev->controller->k->wire, dev->tick + signed_lead, sp->position, velocity, torque,
                          &fixed);
    /* never full: every setpoint the reference holds is one the session's FIFO holds */
    (void)fw_reference_push(dev->reference, &fixed);
}

static void hold(void *context)
{
    struct fw_device *dev = context;
    fw_reference_hold(dev->reference);
}

static void on_end(void *context, const proto_setpoint *last)
{
    struct fw_device *dev = context;
    (void)last;
    if (!dev->reference->holding) { /* take in what is due now, then decelerate and hold */
        (void)fw_reference_update(dev->reference, dev->tick);
    }
    fw_reference_hold(dev->reference);
}

static void reference_counts(void *context, int32_t position[PROTO_MAX_JOINTS])
{
    struct fw_device *dev = context;
    for (unsigned j = 0; j < PROTO_MAX_JOINTS; j++) {
        position[j] = j < FW_JOINTS ? fw_device_angle_counts(dev, dev->reference->position_q28[j]) : 0;
    }
}

static void on_event(void *context, uint8_t kind, uint32_t a, uint32_t b)
{
    struct fw_device *dev = context;
    if (dev->event_count >= FW_DEVICE_EVENTS) {
        dev->events_dropped += 1u;
        return;
    }
    struct fw_device_event *e = &dev->events[dev->event_count++];
    e->tick = dev->tick;
    e->kind = kind;
    e->a = a;
    e->b = b;
}

void fw_device_events_clear(struct fw_device *dev)
{
    dev->event_count = 0;
}

/* --- set-up ------------------------------------------------------------------------------------- */

enum fw_device_status fw_device_init(struct fw_device *dev, struct fw_controller *controller,
                                     struct fw_reference *reference, const proto_session_config *session,
                                     const proto_joint_info *joint_info, const struct fw_device_config *config,
                                     proto_status *session_status)
{
    const struct fw_device_config *c = config;
    proto_session_hooks hooks = {dev, send_message, on_accept, hold, on_end, reference_counts, 0, on_event};
    *session_status = PROTO_OK;
    if ((c->link != FW_LINK_SERIAL && c->link != FW_LINK_CAN) || c->rx_per_tick < 1u ||
        c->telemetry_ticks < 1u || c->adc_range_counts < 1 || c->adc_shift < 1u || c->adc_shift > 30u || session->joint_count != FW_JOINTS ||
        (c->link == FW_LINK_SERIAL && (c->rx_capacity < c->rx_per_tick || c->rx_capacity > FW_DEVICE_RX_CAPACITY)) ||
        (c->link == FW_LINK_CAN && c->rx_per_tick > FW_DEVICE_RX_CAN) || controller->k == 0 ||
        reference->k == 0) {
        return FW_DEVICE_BAD_CONFIG;
    }
    *session_status = proto_session_init(&dev->session, session, joint_info, &hooks);
    if (*session_status != PROTO_OK) {
        return FW_DEVICE_BAD_CONFIG;
    }
    dev->config = *c;
    dev->controller = controller;
    dev->reference = reference;
    dev->tick = -1;
    dev->enabled = false;
    dev->state_seen = PROTO_DISABLED;
    dev->saturated = 0;
    dev->power = INT32_MIN;
    dev->next_telemetry = 0;
    dev->rx_head = dev->rx_count = 0;
    dev->rx_dropped = 0;
    dev->rx_can_count = 0;
    proto_deframer_init(&dev->deframer, c->seed);
    proto_can_reassembler_init(&dev->reassembler, c->seed);
    dev->bad_messages = dev->foreign = 0;
    dev->last_error = PROTO_OK;
    dev->tx_frames = dev->tx_length = 0;
    dev->can_tag = 0;
    dev->tx_dropped = 0;
    dev->event_count = 0;
    dev->events_dropped = 0;
    return FW_DEVICE_OK;
}

/* --- the tick ----------------------------------------------------------------------------------- */

enum fw_device_status fw_device_isr(struct fw_device *dev, const int32_t counts[FW_JOINTS])
{
    int64_t tick = dev->tick + 1;
    bool active = dev->session.state != PROTO_DISABLED && dev->enabled;
    if (fw_controller_isr(dev->controller, counts, active ? dev->reference : 0, tick) != FW_OK) {
        return FW_DEVICE_TICK;
    }
    dev->tick = tick;
    if (active) {
        dev->saturated = (uint8_t)(dev->saturated | dev->controller->saturated);
    }
    return FW_DEVICE_OK;
}

void fw_device_analyzer(struct fw_device *dev, const struct fw_analyzer_counts *reading)
{
    proto_message m; /* every field of the reading set below */
    m.id = PROTO_ANALYZER_READING;
    m.u.analyzer_reading.tick = (uint32_t)dev->tick;
    m.u.analyzer_reading.power = reading->power;
    m.u.analyzer_reading.energy = reading->energy;
    m.u.analyzer_reading.power_range = reading->power_range;
    m.u.analyzer_reading.flags = reading->flags;
    dev->power = reading->power;
    send_message(dev, &m);
}

void fw_device_receive(struct fw_device *dev, const uint8_t *data, size_t n)
{
    size_t room = (size_t)(dev->config.rx_capacity - dev->rx_count);
    size_t take = n < room ? n : room;
    dev->rx_dropped += (uint32_t)(n - take); /* modulo 2^32, as a counter of the line */
    for (size_t i = 0; i < take; i++) {
        dev->rx[(dev->rx_head + dev->rx_count) % dev->config.rx_capacity] = data[i];
        dev->rx_count = (uint16_t)(dev->rx_count + 1u);
    }
}

void fw_device_receive_can(struct fw_device *dev, const proto_can_frame *frame, bool other)
{
    if (dev->rx_can_count >= FW_DEVICE_RX_CAN) {
        dev->rx_dropped += 1u;
        return;
    }
    dev->rx_can_other[dev->rx_can_count] = other;
    dev->rx_can[dev->rx_can_count++] = *frame;
}

static void handle(struct fw_device *dev, uint8_t node, uint8_t msg_id, const uint8_t *payload, size_t length)
{
    proto_message m;
    proto_status status;
    if (node != dev->config.node_id) {
        dev->foreign += 1u;
        return;
    }
    status = proto_decode(msg_id, payload, length, &m, 0);
    if (status != PROTO_OK) {
        dev->bad_messages += 1u;
        dev->last_error = status;
        return;
    }
    proto_session_handle(&dev->session, &m);
}

static void take_serial(struct fw_device *dev)
{
    uint16_t n = dev->rx_count < dev->config.rx_per_tick ? dev->rx_count : dev->config.rx_per_tick;
    proto_frame frame;
    for (uint16_t i = 0; i < n; i++) {
        uint8_t byte = dev->rx[dev->rx_head];
        dev->rx_head = (uint16_t)((dev->rx_head + 1u) % dev->config.rx_capacity);
        if (proto_deframer_push(&dev->deframer, byte, &frame)) {
            handle(dev, frame.node_id, frame.msg_id, frame.payload, frame.length);
        }
    }
    dev->rx_count = (uint16_t)(dev->rx_count - n);
}

static void take_can(struct fw_device *dev)
{
    for (uint16_t i = 0; i < dev->rx_can_count; i++) {
        const proto_can_frame *f = &dev->rx_can[i];
        uint8_t node;
        proto_message m;
        if (dev->rx_can_other[i]) {
            dev->foreign += 1u;
            continue;
        }
        if (!proto_can_feed(&dev->reassembler, f->id, f->data, f->length, &node, &m)) {
            continue;
        }
        if (node != dev->config.node_id) {
            dev->foreign += 1u;
            continue;
        }
        proto_session_handle(&dev->session, &m);
    }
    dev->rx_can_count = 0;
}

static void send_telemetry(struct fw_device *dev, const int32_t adc_counts[FW_JOINTS], uint32_t can_dropped)
{
    proto_message m; /* every field of the telemetry set below, the unused joints to 0 */
    proto_telemetry *t = &m.u.telemetry;
    m.id = PROTO_TELEMETRY;
    t->tick = (uint32_t)dev->tick;
    t->supply_power = dev->power;
    t->saturated = dev->saturated;
    t->rx_dropped = (uint16_t)((dev->config.link == FW_LINK_CAN ? can_dropped : dev->rx_dropped) & 0xFFFFu);
    t->joints = FW_JOINTS;
    for (unsigned j = 0; j < PROTO_MAX_JOINTS; j++) {
        t->position[j] = j < FW_JOINTS ? fw_device_angle_counts(dev, dev->controller->position_q28[j]) : 0;
        t->velocity[j] = j < FW_JOINTS ? fw_device_velocity_counts(dev, dev->controller->velocity_q16[j]) : 0;
        t->current[j] = j < FW_JOINTS ? fw_device_current_counts(dev, adc_counts[j]) : 0;
    }
    send_message(dev, &m);
    dev->saturated = 0;
}

void fw_device_main_loop(struct fw_device *dev, const int32_t adc_counts[FW_JOINTS], uint32_t can_dropped)
{
    uint8_t state;
    proto_session_start_service(&dev->session, (uint32_t)dev->tick);
    if (dev->config.link == FW_LINK_CAN) {
        take_can(dev);
    } else {
        take_serial(dev);
    }
    proto_session_finish_service(&dev->session);
    state = dev->session.state;
    if (state != dev->state_seen) {
        if (state == PROTO_DISABLED) {
            dev->enabled = false;
        } else if (dev->state_seen == PROTO_DISABLED) { /* enabling: hold where the arm is */
            dev->enabled = true;
            start_at(dev);
        }
        if (state != PROTO_STREAMING) { /* stop, fault or new session: decelerate and hold */
            fw_reference_hold(dev->reference);
        }
        dev->state_seen = state;
    }
    if (state == PROTO_STREAMING) {
        (void)proto_session_take_due(&dev->session, (uint32_t)dev->tick, 0, 0);
    }
    if (dev->tick == dev->next_telemetry) { /* tick % telemetry_ticks == 0, without a 64-bit division */
        dev->next_telemetry += dev->config.telemetry_ticks;
        send_telemetry(dev, adc_counts, can_dropped);
    }
}
