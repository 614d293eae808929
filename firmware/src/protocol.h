/* The sensor board's serial protocol (docs/protocols.md, daq/serial_frames.py): frames, CRC, commands.
 * Portable C99: no hardware here, so the same source runs on the board and in the host build CI tests. */
#ifndef RIG_PROTOCOL_H
#define RIG_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#define RIG_SYNC0 0xA5
#define RIG_SYNC1 0x5A
#define RIG_VERSION 1
#define RIG_TYPE_SAMPLES 0x01
#define RIG_TYPE_ACK 0x20
#define RIG_CMD_START 0x10
#define RIG_CMD_STOP 0x11
#define RIG_CMD_SET_RATE 0x12
#define RIG_CHANNELS 6
#define RIG_FRAME_SIZE 42   /* sync 2, version 1, type 1, sequence 4, timestamp 8, 6 x i32, CRC 2 */
#define RIG_COMMAND_SIZE 10 /* sync 2, version 1, command 1, argument 4, CRC 2 */

/* acknowledgement results (the second channel of an ACK frame) */
#define RIG_ACK_OK 0
#define RIG_ACK_BAD_ARGUMENT 1
#define RIG_ACK_UNKNOWN_COMMAND 2

uint16_t rig_crc16(const uint8_t *data, size_t n); /* CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF */

/* one frame into out[RIG_FRAME_SIZE], little-endian */
void rig_encode_frame(uint8_t *out, uint8_t type, uint32_t sequence, uint64_t timestamp_us,
                      const int32_t counts[RIG_CHANNELS]);

/* the host's commands arrive as a byte stream: feed it bytes, it reports whole valid commands and
 * resynchronises on the sync word after garbage or a bad CRC */
typedef struct {
    uint8_t buf[RIG_COMMAND_SIZE];
    size_t n;
    uint32_t rejected; /* candidates whose version or CRC failed */
} rig_command_parser;

void rig_parser_init(rig_command_parser *p);
/* returns 1 and sets *command, *argument when byte completes a valid command, else 0 */
int rig_parser_feed(rig_command_parser *p, uint8_t byte, uint8_t *command, uint32_t *argument);

#endif
