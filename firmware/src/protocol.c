#include "protocol.h"

#include <string.h>

uint16_t rig_crc16(const uint8_t *data, size_t n) {
    uint16_t crc = 0xFFFF;
    for (size_t i = 0; i < n; i++) {
        crc ^= (uint16_t)data[i] << 8;
        for (int b = 0; b < 8; b++)
            crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
    }
    return crc;
}

static void put_le(uint8_t *out, uint64_t value, int bytes) {
    for (int i = 0; i < bytes; i++) out[i] = (uint8_t)(value >> (8 * i));
}

void rig_encode_frame(uint8_t *out, uint8_t type, uint32_t sequence, uint64_t timestamp_us,
                      const int32_t counts[RIG_CHANNELS]) {
    out[0] = RIG_SYNC0;
    out[1] = RIG_SYNC1;
    out[2] = RIG_VERSION;
    out[3] = type;
    put_le(out + 4, sequence, 4);
    put_le(out + 8, timestamp_us, 8);
    for (int c = 0; c < RIG_CHANNELS; c++) put_le(out + 16 + 4 * c, (uint32_t)counts[c], 4);
    put_le(out + 40, rig_crc16(out + 2, 38), 2);
}

void rig_parser_init(rig_command_parser *p) {
    memset(p, 0, sizeof *p);
}

int rig_parser_feed(rig_command_parser *p, uint8_t byte, uint8_t *command, uint32_t *argument) {
    if (p->n == 0 && byte != RIG_SYNC0) return 0;
    if (p->n == 1 && byte != RIG_SYNC1) {
        p->n = byte == RIG_SYNC0 ? 1 : 0; /* A5 A5 5A: the second A5 may start the frame */
        return 0;
    }
    p->buf[p->n++] = byte;
    if (p->n < RIG_COMMAND_SIZE) return 0;
    uint16_t crc = (uint16_t)(p->buf[8] | (p->buf[9] << 8));
    int valid = p->buf[2] == RIG_VERSION && crc == rig_crc16(p->buf + 2, 6);
    if (!valid) {
        /* resynchronise: a real command may start at a later sync word of what was collected, so
         * the bytes after the first go through the parser again (nine cannot complete a command) */
        uint8_t rest[RIG_COMMAND_SIZE - 1];
        memcpy(rest, p->buf + 1, sizeof rest);
        p->rejected++;
        p->n = 0;
        for (size_t i = 0; i < sizeof rest; i++) rig_parser_feed(p, rest[i], command, argument);
        return 0;
    }
    *command = p->buf[3];
    *argument = (uint32_t)p->buf[4] | ((uint32_t)p->buf[5] << 8) | ((uint32_t)p->buf[6] << 16) |
                ((uint32_t)p->buf[7] << 24);
    p->n = 0;
    return 1;
}
