/* The sensor board: sample the ADC on a hardware timer at the commanded rate and stream numbered,
 * time-stamped, CRC-protected frames; start, stop and set-rate commands are acknowledged.
 *
 * The timer's interrupt only samples and queues a frame; the main loop writes them, so a slow link
 * never delays a sample. When the queue is full the frame is dropped and its sequence number is
 * still used: the host sees the gap and counts it (daq/serial_frames.py). */
#include "app.h"

#include "board.h"
#include "protocol.h"

static uint8_t queue[RIG_QUEUE_FRAMES][RIG_FRAME_SIZE];
static volatile uint32_t head, tail; /* written by the interrupt, read by the loop */
static volatile uint32_t sequence, dropped;
static volatile uint64_t stream_start_us;
static uint32_t rate_hz = 1000;
static int streaming;
static rig_command_parser parser;

void app_init(void) {
    head = tail = sequence = dropped = 0;
    rate_hz = 1000;
    streaming = 0;
    rig_parser_init(&parser);
}

uint32_t app_dropped(void) { return dropped; }

void app_tick(void) {
    int32_t counts[RIG_CHANNELS];
    uint64_t now = hal_micros();
    hal_adc_read(counts);
    uint32_t seq = sequence++;
    if (head - tail >= RIG_QUEUE_FRAMES) {
        dropped++;
        return;
    }
    rig_encode_frame(queue[head % RIG_QUEUE_FRAMES], RIG_TYPE_SAMPLES, seq, now - stream_start_us, counts);
    head++;
}

static void acknowledge(uint8_t command, int32_t result) {
    int32_t counts[RIG_CHANNELS] = {command, result, 0, 0, 0, 0};
    uint8_t frame[RIG_FRAME_SIZE];
    rig_encode_frame(frame, RIG_TYPE_ACK, 0, 0, counts);
    hal_serial_write(frame, sizeof frame);
}

static void handle(uint8_t command, uint32_t argument) {
    switch (command) {
    case RIG_CMD_START:
        if (!streaming) {
            sequence = 0;
            head = tail = 0;
            stream_start_us = hal_micros();
            hal_timer(1000000u / rate_hz, app_tick);
            streaming = 1;
        }
        acknowledge(command, RIG_ACK_OK);
        break;
    case RIG_CMD_STOP:
        hal_timer(0, 0);
        streaming = 0;
        acknowledge(command, RIG_ACK_OK);
        break;
    case RIG_CMD_SET_RATE:
        /* whole microseconds per period: 1e6 / rate must be exact, or the host's rate is not the board's */
        if (argument < RIG_RATE_MIN_HZ || argument > RIG_RATE_MAX_HZ || 1000000u % argument != 0) {
            acknowledge(command, RIG_ACK_BAD_ARGUMENT);
            break;
        }
        rate_hz = argument;
        if (streaming) hal_timer(1000000u / rate_hz, app_tick);
        acknowledge(command, RIG_ACK_OK);
        break;
    default:
        acknowledge(command, RIG_ACK_UNKNOWN_COMMAND);
    }
}

void app_poll(void) {
    uint8_t in[64];
    size_t n = hal_serial_read(in, sizeof in);
    for (size_t i = 0; i < n; i++) {
        uint8_t command;
        uint32_t argument;
        if (rig_parser_feed(&parser, in[i], &command, &argument)) handle(command, argument);
    }
    while (tail != head) {
        hal_serial_write(queue[tail % RIG_QUEUE_FRAMES], RIG_FRAME_SIZE);
        tail++;
    }
}
