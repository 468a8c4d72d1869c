/* The plant link of the processor in the loop (docs/PIL.md): the frames the rig's bridge and the
 * firmware exchange on UART1, one of each a control tick, without I/O (bytes in, frames out).
 *
 * Every frame is a length byte (1..255, the bytes after it) and that many bytes. Numbers are
 * little-endian, or LEB128 varints (zigzag for signed values: 0, -1, 1, -2 ... as 0, 1, 2, 3 ...).
 * The link is a loopback socket in the emulator: reliable and ordered, so there is no CRC. */
#ifndef PIL_LINK_H
#define PIL_LINK_H

#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>

#define PIL_VERSION 2u
#define PIL_FRAME_MAX 255u

/* The first byte of a frame from the bridge. */
#define PIL_CONFIG 0x80u     /* the device's configuration, once, before any tick */
#define PIL_EXIT 0x40u       /* end the run (semihosting exit 0) */
#define PIL_MAIN_LOOP 0x01u  /* a tick: run the previous tick's main loop first */
#define PIL_ADC 0x02u        /* ... its current ADC counts follow (a Telemetry tick) */
#define PIL_READINGS_SHIFT 2u /* ... bits 2..4: the analyzer readings of the previous tick */
#define PIL_READINGS_MASK 0x1Cu

/* The first byte of a frame from the firmware. */
#define PIL_READY 0x52u      /* 'R': booted; then PIL_VERSION and the joint count */
#define PIL_CONFIGURED 0x4Bu /* 'K': then the status (0: configured, else what the device refused) */
#define PIL_TICK 0x80u       /* a tick's answer: bits 0..1 the state, and: */
#define PIL_ENABLED 0x04u    /* ... the drive's outputs on */
#define PIL_STATUS 0x08u     /* ... faults, taken, streams ended and rx dropped follow (they changed) */
#define PIL_REFUSED 0x10u    /* ... the ISR refused the tick */

/* Assembles frames from bytes: pil_rx_push answers true when `byte` completed one, which is then
 * rx->frame[0..rx->length). */
struct pil_rx {
    uint8_t frame[PIL_FRAME_MAX];
    uint16_t length; /* of the frame being assembled; 0 while waiting for a length byte */
    uint16_t have;
};
void pil_rx_init(struct pil_rx *rx);
bool pil_rx_push(struct pil_rx *rx, uint8_t byte);

/* Reads a frame's fields in order; `bad` once any read ran past its end or a varint is too long. */
struct pil_reader {
    const uint8_t *data;
    size_t length;
    size_t at;
    bool bad;
};
uint8_t pil_get_u8(struct pil_reader *r);
uint16_t pil_get_u16(struct pil_reader *r);
uint32_t pil_get_u32(struct pil_reader *r);
uint64_t pil_get_varint(struct pil_reader *r);
int64_t pil_get_signed(struct pil_reader *r); /* a zigzag varint */

/* Writes a frame: pil_begin leaves room for the length byte, pil_end fills it in and answers the
 * frame's whole length (0 if it overflowed). */
struct pil_writer {
    uint8_t data[PIL_FRAME_MAX + 1u];
    size_t at;
    bool overflow;
};
void pil_begin(struct pil_writer *w);
void pil_put_u8(struct pil_writer *w, uint8_t value);
void pil_put_varint(struct pil_writer *w, uint64_t value);
void pil_put_signed(struct pil_writer *w, int64_t value);
size_t pil_end(struct pil_writer *w);

#endif
