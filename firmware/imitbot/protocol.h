/* The imitbot serial protocol, C side (docs/protocol.md). Shared by the firmware and the host test.
 *
 * Frame on the wire: COBS(payload) 0x00, payload = [type u8][seq u16 LE][fields][CRC-16/CCITT-FALSE
 * u16 LE over type..fields]. Multi-byte fields are little endian and packed without padding.
 */
#ifndef IMITBOT_PROTOCOL_H
#define IMITBOT_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define PROTO_VERSION 1
#define PROTO_BAUDRATE 115200UL
#define PROTO_MAX_PAYLOAD 32
#define PROTO_MAX_FRAME (PROTO_MAX_PAYLOAD + 2) /* COBS-encoded, without the delimiter */
#define PROTO_BOARD_FIRMWARE 1
#define PROTO_BOARD_EMULATOR 2
#define PROTO_STEER_MAX 32767
#define PROTO_THROTTLE_MAX 65535U

enum proto_type {
    PROTO_DRIVE = 0x01,
    PROTO_ESTOP = 0x02,
    PROTO_ARM = 0x03,
    PROTO_PING = 0x04,
    PROTO_HELLO = 0x81,
    PROTO_STATUS = 0x82
};

enum proto_state { PROTO_IDLE = 0, PROTO_RUN = 1, PROTO_WATCHDOG = 2, PROTO_ESTOP_LATCHED = 3 };

/* Why a frame was dropped; all of them count as a CRC error in STATUS. */
enum proto_error {
    PROTO_OK = 0,
    PROTO_ERR_COBS = -1,
    PROTO_ERR_SHORT = -2,
    PROTO_ERR_CRC = -3,
    PROTO_ERR_TYPE = -4,
    PROTO_ERR_LENGTH = -5,
    PROTO_ERR_LONG = -6
};

typedef struct {
    uint8_t version;
    uint8_t board;
    uint32_t build;
} proto_hello_t;

typedef struct {
    uint16_t last_seq;
    uint8_t state;
    uint8_t pwm_left;
    uint8_t pwm_right;
    uint32_t ticks_left;
    uint32_t ticks_right;
    uint16_t crc_errors;
    uint16_t stale;
    uint16_t refused;
    uint32_t uptime_ms;
} proto_status_t;

typedef struct {
    uint8_t type;
    uint16_t seq;
    union {
        struct {
            int16_t steer;
            uint16_t throttle;
        } drive;
        struct {
            uint16_t throttle;
        } arm;
        proto_hello_t hello;
        proto_status_t status;
    } u;
} proto_msg_t;

/* Incremental receiver: feed bytes one at a time; resynchronises on every 0x00. */
typedef struct {
    uint8_t buf[PROTO_MAX_FRAME];
    uint8_t len;
    uint8_t overflow;
} proto_rx_t;

enum proto_rx_result { PROTO_RX_NONE = 0, PROTO_RX_MSG = 1, PROTO_RX_BAD = 2 };

uint16_t proto_crc16(const uint8_t *data, size_t n);
size_t proto_cobs_encode(const uint8_t *in, size_t n, uint8_t *out);
/* Returns the decoded length, or (size_t)-1 for a malformed input or one that does not fit in cap. */
size_t proto_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap);
/* Field bytes of a message type, or -1 for an unknown type. */
int proto_field_len(uint8_t type);
/* Writes the frame with its trailing 0x00 into out (PROTO_MAX_FRAME + 1 bytes); returns its length. */
size_t proto_encode(const proto_msg_t *msg, uint8_t *out);
/* Decodes one frame (without the delimiter); returns PROTO_OK or a proto_error. */
int proto_decode(const uint8_t *frame, size_t n, proto_msg_t *msg);
/* True when seq a comes after b in 16-bit serial-number arithmetic (RFC 1982). */
int proto_seq_newer(uint16_t a, uint16_t b);
void proto_rx_init(proto_rx_t *rx);
int proto_rx_feed(proto_rx_t *rx, uint8_t byte, proto_msg_t *msg);

#ifdef __cplusplus
}
#endif

#endif
