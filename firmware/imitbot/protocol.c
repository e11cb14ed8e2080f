/* The imitbot serial protocol, C side: CRC, COBS, message packing (see protocol.h). */
#include "protocol.h"

#define PROTO_BAD_LEN ((size_t)-1)

uint16_t proto_crc16(const uint8_t *data, size_t n)
{
    uint16_t crc = 0xFFFF;
    for (size_t i = 0; i < n; i++) {
        crc ^= (uint16_t)((uint16_t)data[i] << 8);
        for (uint8_t b = 0; b < 8; b++)
            crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
    }
    return crc;
}

size_t proto_cobs_encode(const uint8_t *in, size_t n, uint8_t *out)
{
    size_t code_at = 0, o = 1;
    uint8_t code = 1;
    for (size_t i = 0; i < n; i++) {
        if (in[i] == 0) {
            out[code_at] = code;
            code_at = o++;
            code = 1;
            continue;
        }
        out[o++] = in[i];
        if (++code == 0xFF) {
            out[code_at] = code;
            code = 1;
            /* A full block that ends the input needs no trailing code byte. */
            if (i + 1 == n)
                return o;
            code_at = o++;
        }
    }
    out[code_at] = code;
    return o;
}

size_t proto_cobs_decode(const uint8_t *in, size_t n, uint8_t *out, size_t cap)
{
    size_t i = 0, o = 0;
    while (i < n) {
        uint8_t code = in[i++];
        if (code == 0)
            return PROTO_BAD_LEN;
        for (uint8_t k = 1; k < code; k++) {
            if (i >= n || in[i] == 0 || o >= cap)
                return PROTO_BAD_LEN;
            out[o++] = in[i++];
        }
        if (code != 0xFF && i < n) {
            if (o >= cap)
                return PROTO_BAD_LEN;
            out[o++] = 0;
        }
    }
    return o;
}

int proto_field_len(uint8_t type)
{
    switch (type) {
    case PROTO_DRIVE: return 4;
    case PROTO_ESTOP: return 0;
    case PROTO_ARM: return 2;
    case PROTO_PING: return 0;
    case PROTO_HELLO: return 6;
    case PROTO_STATUS: return 23;
    default: return -1;
    }
}

static uint8_t *put16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    return p + 2;
}

static uint8_t *put32(uint8_t *p, uint32_t v)
{
    put16(p, (uint16_t)v);
    return put16(p + 2, (uint16_t)(v >> 16));
}

static uint16_t get16(const uint8_t *p)
{
    return (uint16_t)(p[0] | ((uint16_t)p[1] << 8));
}

static uint32_t get32(const uint8_t *p)
{
    return get16(p) | ((uint32_t)get16(p + 2) << 16);
}

size_t proto_encode(const proto_msg_t *msg, uint8_t *out)
{
    uint8_t payload[PROTO_MAX_PAYLOAD];
    uint8_t *p = payload;
    *p++ = msg->type;
    p = put16(p, msg->seq);
    switch (msg->type) {
    case PROTO_DRIVE:
        p = put16(p, (uint16_t)msg->u.drive.steer);
        p = put16(p, msg->u.drive.throttle);
        break;
    case PROTO_ARM:
        p = put16(p, msg->u.arm.throttle);
        break;
    case PROTO_HELLO:
        *p++ = msg->u.hello.version;
        *p++ = msg->u.hello.board;
        p = put32(p, msg->u.hello.build);
        break;
    case PROTO_STATUS: {
        const proto_status_t *s = &msg->u.status;
        p = put16(p, s->last_seq);
        *p++ = s->state;
        *p++ = s->pwm_left;
        *p++ = s->pwm_right;
        p = put32(p, s->ticks_left);
        p = put32(p, s->ticks_right);
        p = put16(p, s->crc_errors);
        p = put16(p, s->stale);
        p = put16(p, s->refused);
        p = put32(p, s->uptime_ms);
        break;
    }
    default:
        break;
    }
    p = put16(p, proto_crc16(payload, (size_t)(p - payload)));
    size_t n = proto_cobs_encode(payload, (size_t)(p - payload), out);
    out[n] = 0;
    return n + 1;
}

int proto_decode(const uint8_t *frame, size_t n, proto_msg_t *msg)
{
    uint8_t payload[PROTO_MAX_PAYLOAD];
    if (n > PROTO_MAX_FRAME)
        return PROTO_ERR_LONG;
    size_t len = proto_cobs_decode(frame, n, payload, sizeof payload);
    if (len == PROTO_BAD_LEN)
        return PROTO_ERR_COBS;
    if (len < 5)
        return PROTO_ERR_SHORT;
    if (proto_crc16(payload, len - 2) != get16(payload + len - 2))
        return PROTO_ERR_CRC;
    int fields = proto_field_len(payload[0]);
    if (fields < 0)
        return PROTO_ERR_TYPE;
    if ((size_t)fields != len - 5)
        return PROTO_ERR_LENGTH;
    const uint8_t *f = payload + 3;
    msg->type = payload[0];
    msg->seq = get16(payload + 1);
    switch (msg->type) {
    case PROTO_DRIVE:
        msg->u.drive.steer = (int16_t)get16(f);
        msg->u.drive.throttle = get16(f + 2);
        break;
    case PROTO_ARM:
        msg->u.arm.throttle = get16(f);
        break;
    case PROTO_HELLO:
        msg->u.hello.version = f[0];
        msg->u.hello.board = f[1];
        msg->u.hello.build = get32(f + 2);
        break;
    case PROTO_STATUS: {
        proto_status_t *s = &msg->u.status;
        s->last_seq = get16(f);
        s->state = f[2];
        s->pwm_left = f[3];
        s->pwm_right = f[4];
        s->ticks_left = get32(f + 5);
        s->ticks_right = get32(f + 9);
        s->crc_errors = get16(f + 13);
        s->stale = get16(f + 15);
        s->refused = get16(f + 17);
        s->uptime_ms = get32(f + 19);
        break;
    }
    default:
        break;
    }
    return PROTO_OK;
}

int proto_seq_newer(uint16_t a, uint16_t b)
{
    return (int16_t)(uint16_t)(a - b) > 0;
}

void proto_rx_init(proto_rx_t *rx)
{
    rx->len = 0;
    rx->overflow = 0;
}

int proto_rx_feed(proto_rx_t *rx, uint8_t byte, proto_msg_t *msg)
{
    if (byte != 0) {
        if (rx->len < PROTO_MAX_FRAME)
            rx->buf[rx->len++] = byte;
        else
            rx->overflow = 1;
        return PROTO_RX_NONE;
    }
    if (rx->len == 0 && !rx->overflow)
        return PROTO_RX_NONE; /* back-to-back delimiters carry nothing */
    int err = rx->overflow ? PROTO_ERR_LONG : proto_decode(rx->buf, rx->len, msg);
    proto_rx_init(rx);
    return err == PROTO_OK ? PROTO_RX_MSG : PROTO_RX_BAD;
}
