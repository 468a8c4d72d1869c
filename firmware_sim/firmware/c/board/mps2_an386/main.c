/* The firmware image's main on mps2-an386.
 *
 * Processor in the loop (docs/PIL.md, the default): the whole device (device.h) in lockstep with a
 * plant on the other end of UART1. The firmware announces itself (PIL_READY), takes its
 * configuration (PIL_CONFIG: the session, the link, the encoders at power-up, the JointInfo it
 * announces), and then ticks on each sensor frame: the previous tick's main loop with its inputs
 * (ADC counts on a Telemetry tick, the analyzer's readings), then this tick's ISR on its encoder
 * counts; it answers the duties, its state and the processor cycles each took. The protocol's bytes
 * come and go on UART0 between frames. Timer0 stays off: the plant's frames are the tick, so
 * emulated time cannot drift from the plant's, whatever the machine's load.
 *
 * Built with -DBOARD_EXIT_AFTER_TICKS=N (make image IMAGE_DEFINES=...) it is the smoke image
 * instead: the control ISR on every Timer0 tick at a fixed pose, ending after N ticks with
 * BOARD_EXIT_OK through semihosting. Constants that fw_constants_check refuses, or a tick the ISR
 * refuses, end either with BOARD_EXIT_FAULT. */
#include <stdint.h>

#include "board.h"
#include "control.h"
#include "device.h"
#include "fw_constants_default.h"
#include "pil_link.h"

#define BOARD_BAUD 115200u

/* The one instance of each, owned by the board layer (named: bench/bench_isr_cycles.py calls the
 * ISR on them in an emulator). */
const struct fw_constants board_constants = FW_CONSTANTS_DEFAULT_INIT;
struct fw_controller board_controller;
struct fw_reference board_reference;

#ifdef BOARD_EXIT_AFTER_TICKS

static volatile int64_t board_ticks;

static void control_tick(void)
{
    int32_t counts[FW_JOINTS];
    int64_t tick = board_ticks;

    board_encoder_counts(counts);
    if (fw_controller_isr(&board_controller, counts, &board_reference, tick) != FW_OK) {
        board_exit(BOARD_EXIT_FAULT);
    }
    board_pwm_write(board_controller.duty_q15);
    board_ticks = tick + 1;
}

int main(void)
{
    int32_t counts[FW_JOINTS];

    board_init(BOARD_BAUD);
    if (fw_constants_check(&board_constants) != FW_CONSTANTS_OK) {
        board_exit(BOARD_EXIT_FAULT);
    }
    fw_controller_init(&board_controller, &board_constants);
    fw_reference_init(&board_reference, &board_constants);
    board_encoder_counts(counts);
    fw_controller_prime(&board_controller, counts);
    fw_reference_start_at(&board_reference, board_controller.position_q28);
    board_start_tick((uint32_t)board_constants.rate_hz, control_tick);
    for (;;) {
        board_wait_for_interrupt();
        if (board_ticks >= (int64_t)(BOARD_EXIT_AFTER_TICKS)) {
            board_exit(BOARD_EXIT_OK);
        }
    }
}

#else

struct fw_device board_device;
static bool board_configured;
static int32_t board_counts[FW_JOINTS];   /* the encoders at the last ISR */
static uint32_t board_main_cycles;        /* the last main loop's cycles */
static struct pil_rx board_plant_rx;
/* Pacing the protocol (docs/PIL.md): the protocol bytes UART0 has received since power-up, the
 * count the bridge said it had forwarded (both mod 2^32), and the tick frame that waits for them. */
static uint32_t board_rx_count, board_rx_due;
static bool board_tick_waiting;
static size_t board_tick_at; /* where the waiting frame's tick body begins */
/* what the last answer with PIL_STATUS said */
static uint16_t sent_faults;
static uint32_t sent_taken, sent_streams, sent_dropped;
static bool sent_status;

static void send(enum board_uart uart, const uint8_t *data, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        while (board_uart_put(uart, data[i]) != 0) {
        }
    }
}

static void answer(const struct pil_writer *w, size_t n)
{
    if (n == 0u) {
        board_exit(BOARD_EXIT_PLANT);
    }
    send(BOARD_UART_PLANT, w->data, n);
}

static void configure(struct pil_reader *r)
{
    proto_session_config session;
    struct fw_device_config link;
    int32_t counts[FW_JOINTS];
    struct pil_writer w;
    uint8_t status = 1u; /* refused */

    session.node_id = pil_get_u8(r);
    session.joint_count = pil_get_u8(r);
    session.fifo_depth = pil_get_u16(r);
    session.control_rate_hz = pil_get_u16(r);
    session.watchdog_ticks = pil_get_u16(r);
    session.host_timeout_ticks = pil_get_u16(r);
    session.heartbeat_ticks = pil_get_u16(r);
    link.link = pil_get_u8(r);
    link.node_id = pil_get_u8(r);
    link.seed = pil_get_u16(r);
    link.rx_per_tick = pil_get_u16(r);
    link.rx_capacity = pil_get_u16(r);
    link.telemetry_ticks = pil_get_u16(r);
    link.adc_range_counts = (int32_t)pil_get_u32(r);
    link.adc_shift = pil_get_u8(r);
    for (unsigned j = 0; j < FW_JOINTS; j++) {
        counts[j] = (int32_t)pil_get_u32(r);
    }
    proto_message info;
    proto_where where;
    if (!r->bad && !board_configured && session.control_rate_hz == board_constants.rate_hz &&
        proto_decode(PROTO_JOINT_INFO, r->data + r->at, r->length - r->at, &info, &where) == PROTO_OK) {
        proto_status session_status;
        fw_controller_prime(&board_controller, counts);
        fw_reference_start_at(&board_reference, board_controller.position_q28);
        if (fw_device_init(&board_device, &board_controller, &board_reference, &session, &info.u.joint_info,
                           &link, &session_status) == FW_DEVICE_OK) {
            status = 0u;
            board_configured = true;
            for (unsigned j = 0; j < FW_JOINTS; j++) {
                board_counts[j] = counts[j];
            }
        } else {
            status = session_status != PROTO_OK ? 2u : 3u;
        }
    }
    pil_begin(&w);
    pil_put_u8(&w, PIL_CONFIGURED);
    pil_put_u8(&w, status);
    answer(&w, pil_end(&w));
}

/* The previous tick's main loop, then this tick's ISR, and the answer: run once UART0 has received
 * every protocol byte the bridge had forwarded when it sent the frame (run_tick). */
static void run_tick(struct pil_reader *r, uint8_t head)
{
    struct fw_device *dev = &board_device;
    int32_t adc[FW_JOINTS] = {0, 0, 0};
    struct fw_analyzer_counts readings[PIL_READINGS_MASK >> PIL_READINGS_SHIFT];
    unsigned n_readings = (head & PIL_READINGS_MASK) >> PIL_READINGS_SHIFT;
    int32_t counts[FW_JOINTS];

    if ((head & PIL_ADC) != 0u) {
        for (unsigned j = 0; j < FW_JOINTS; j++) {
            int64_t v = pil_get_signed(r);
            r->bad |= v < INT32_MIN || v > INT32_MAX;
            adc[j] = (int32_t)v;
        }
    }
    for (unsigned i = 0; i < n_readings; i++) {
        int64_t power = pil_get_signed(r);
        r->bad |= power < INT32_MIN || power > INT32_MAX;
        readings[i].power = (int32_t)power;
        readings[i].energy = pil_get_signed(r);
        uint64_t range = pil_get_varint(r);
        r->bad |= range > UINT32_MAX;
        readings[i].power_range = (uint32_t)range;
        readings[i].flags = pil_get_u8(r);
    }
    for (unsigned j = 0; j < FW_JOINTS; j++) {
        int64_t v = (int64_t)board_counts[j] + pil_get_signed(r); /* a delta: |delta| < 2^63 - 2^31 */
        r->bad |= v < INT32_MIN || v > INT32_MAX;
        counts[j] = (int32_t)v;
    }
    if (r->bad || r->at != r->length || !board_configured) {
        board_exit(BOARD_EXIT_PLANT);
    }
    uint32_t sent = 0u; /* protocol bytes this main loop sent */
    if ((head & PIL_MAIN_LOOP) != 0u) {
        for (unsigned i = 0; i < n_readings; i++) {
            fw_device_analyzer(dev, &readings[i]);
        }
        uint32_t start = board_cycles();
        fw_device_main_loop(dev, adc, 0u);
        board_main_cycles = (board_cycles() - start) & 0x00FFFFFFu;
        for (uint16_t i = 0; i < dev->tx_frames; i++) {
            size_t length;
            const uint8_t *frame = fw_device_tx_frame(dev, i, &length);
            send(BOARD_UART_PROTOCOL, frame, length);
            sent += (uint32_t)length;
        }
        fw_device_tx_clear(dev);
        fw_device_events_clear(dev);
    }
    uint32_t start = board_cycles();
    enum fw_device_status status = fw_device_isr(dev, counts);
    uint32_t isr_cycles = (board_cycles() - start) & 0x00FFFFFFu;
    board_pwm_write(board_controller.duty_q15);
    for (unsigned j = 0; j < FW_JOINTS; j++) {
        board_counts[j] = counts[j];
    }

    struct pil_writer w;
    uint8_t state = dev->session.state;
    uint8_t flags = (uint8_t)(PIL_TICK | (state & 3u));
    bool changed = !sent_status || dev->session.faults != sent_faults || dev->session.taken != sent_taken ||
                   dev->session.streams_ended != sent_streams || dev->rx_dropped != sent_dropped;
    if (dev->enabled) {
        flags |= PIL_ENABLED;
    }
    if (changed) {
        flags |= PIL_STATUS;
    }
    if (status != FW_DEVICE_OK) {
        flags |= PIL_REFUSED;
    }
    pil_begin(&w);
    pil_put_u8(&w, flags);
    for (unsigned j = 0; j < FW_JOINTS; j++) {
        pil_put_signed(&w, board_controller.duty_q15[j]);
    }
    pil_put_varint(&w, isr_cycles);
    pil_put_varint(&w, board_main_cycles);
    pil_put_varint(&w, sent);
    if (changed) {
        sent_status = true;
        sent_faults = dev->session.faults;
        sent_taken = dev->session.taken;
        sent_streams = dev->session.streams_ended;
        sent_dropped = dev->rx_dropped;
        pil_put_varint(&w, sent_faults);
        pil_put_varint(&w, sent_taken);
        pil_put_varint(&w, sent_streams);
        pil_put_varint(&w, sent_dropped);
    }
    answer(&w, pil_end(&w));
}

/* Whether the waiting tick's main loop parses what it would with every forwarded byte in the ring
 * (the in-process link's socket pair has them all): they are all in (mod 2^32: the difference,
 * signed), or the ring holds at least a tick's budget of them and all that are still on their way
 * fit beside what it holds (so none would be dropped either way). Then the budget's bytes parsed,
 * and so the acknowledgements, come a tick at a time while a burst is still crossing the UART. */
static bool tick_may_run(void)
{
    int32_t outstanding = (int32_t)(board_rx_due - board_rx_count);
    const struct fw_device *dev = &board_device;

    if (outstanding <= 0) {
        return true;
    }
    return dev->rx_count >= dev->config.rx_per_tick &&
           (uint32_t)outstanding + dev->rx_count <= (uint32_t)dev->config.rx_capacity;
}

/* A tick's frame begins with the protocol bytes the bridge forwarded to UART0 since the last one:
 * the tick waits (in main) until UART0 has received them all, so that emulated time never runs
 * ahead of the host's bytes (docs/PIL.md, pacing). */
static void tick(struct pil_reader *r)
{
    uint64_t forwarded = pil_get_varint(r);
    if (r->bad || forwarded > UINT32_MAX) {
        board_exit(BOARD_EXIT_PLANT);
    }
    board_rx_due += (uint32_t)forwarded;
    board_tick_at = r->at;
    board_tick_waiting = true;
}

static void plant_frame(const struct pil_rx *rx)
{
    struct pil_reader r = {rx->frame, rx->have, 1u, false};
    uint8_t head = rx->frame[0];

    if (head == PIL_CONFIG) {
        configure(&r);
    } else if (head == PIL_EXIT) {
        board_exit(BOARD_EXIT_OK);
    } else if ((head & ~(PIL_MAIN_LOOP | PIL_ADC | PIL_READINGS_MASK)) == 0u) {
        tick(&r);
    } else {
        board_exit(BOARD_EXIT_PLANT);
    }
}

int main(void)
{
    struct pil_writer w;

    board_init(BOARD_BAUD);
    if (fw_constants_check(&board_constants) != FW_CONSTANTS_OK) {
        board_exit(BOARD_EXIT_FAULT);
    }
    fw_controller_init(&board_controller, &board_constants);
    fw_reference_init(&board_reference, &board_constants);
    pil_rx_init(&board_plant_rx);
    board_cycles_start();
    board_listen();
    pil_begin(&w);
    pil_put_u8(&w, PIL_READY);
    pil_put_u8(&w, PIL_VERSION);
    pil_put_u8(&w, FW_JOINTS);
    answer(&w, pil_end(&w));
    for (;;) {
        bool busy = false;
        int byte = board_uart_get(BOARD_UART_PROTOCOL);
        if (byte >= 0) {
            busy = true;
            board_rx_count++;
            if (board_configured) { /* before it, nobody speaks the protocol: dropped */
                uint8_t b = (uint8_t)byte;
                fw_device_receive(&board_device, &b, 1u);
            }
        }
        if (board_tick_waiting) {
            if (tick_may_run()) {
                struct pil_reader r = {board_plant_rx.frame, board_plant_rx.have, board_tick_at, false};
                board_tick_waiting = false;
                run_tick(&r, board_plant_rx.frame[0]);
                busy = true;
            }
            /* the bridge sends nothing more before the answer: UART1 is not read meanwhile */
        } else {
            byte = board_uart_get(BOARD_UART_PLANT);
            if (byte >= 0) {
                busy = true;
                if (pil_rx_push(&board_plant_rx, (uint8_t)byte)) {
                    plant_frame(&board_plant_rx);
                }
            }
        }
        if (!busy) {
            board_wait_for_bytes();
        }
    }
}

#endif
