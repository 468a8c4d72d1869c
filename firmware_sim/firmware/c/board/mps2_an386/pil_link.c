/* The plant link's frames (pil_link.h). */
#include "pil_link.h"

void pil_rx_init(struct pil_rx *rx)
{
    rx->length = 0u;
    rx->have = 0u;
}

bool pil_rx_push(struct pil_rx *rx, uint8_t byte)
{
    if (rx->length == 0u) {
        rx->length = byte; /* a length byte of 0 is an empty frame: skipped */
        rx->have = 0u;
        return false;
    }
    rx->frame[rx->have++] = byte;
    if (rx->have < rx->length) {
        return false;
    }
    rx->have = rx->length;
    rx->length = 0u;
    return true;
}

uint8_t pil_get_u8(struct pil_reader *r)
{
    if (r->at >= r->length) {
        r->bad = true;
        return 0u;
    }
    return r->data[r->at++];
}

uint16_t pil_get_u16(struct pil_reader *r)
{
    uint16_t lo = pil_get_u8(r);
    return (uint16_t)(lo | (uint16_t)(pil_get_u8(r) << 8));
}

uint32_t pil_get_u32(struct pil_reader *r)
{
    uint32_t lo = pil_get_u16(r);
    return lo | ((uint32_t)pil_get_u16(r) << 16);
}

uint64_t pil_get_varint(struct pil_reader *r)
{
    uint64_t value = 0u;
    for (unsigned shift = 0u; shift < 64u; shift += 7u) {
        uint8_t byte = pil_get_u8(r);
        value |= (uint64_t)(byte & 0x7Fu) << shift;
        if ((byte & 0x80u) == 0u) {
            return value;
        }
    }
    r->bad = true; /* more than ten bytes */
    return 0u;
}

int64_t pil_get_signed(struct pil_reader *r)
{
    uint64_t z = pil_get_varint(r);
    uint64_t magnitude = z >> 1; /* < 2^63 */
    /* odd: -(magnitude + 1), written so that magnitude 2^63 - 1 gives INT64_MIN without overflow */
    return (z & 1u) != 0u ? -(int64_t)magnitude - 1 : (int64_t)magnitude;
}

void pil_begin(struct pil_writer *w)
{
    w->at = 1u;
    w->overflow = false;
}

void pil_put_u8(struct pil_writer *w, uint8_t value)
{
    if (w->at >= sizeof w->data) {
        w->overflow = true;
        return;
    }
    w->data[w->at++] = value;
}

void pil_put_varint(struct pil_writer *w, uint64_t value)
{
    while (value >= 0x80u) {
        pil_put_u8(w, (uint8_t)(value | 0x80u));
        value >>= 7;
    }
    pil_put_u8(w, (uint8_t)value);
}

void pil_put_signed(struct pil_writer *w, int64_t value)
{
    /* 2|v| for v >= 0, 2|v| - 1 for v < 0, in unsigned arithmetic (no overflow at INT64_MIN) */
    uint64_t z = value < 0 ? ((~(uint64_t)value) << 1) | 1u : (uint64_t)value << 1;
    pil_put_varint(w, z);
}

size_t pil_end(struct pil_writer *w)
{
    if (w->overflow || w->at < 2u) {
        return 0u;
    }
    w->data[0] = (uint8_t)(w->at - 1u);
    return w->at;
}
