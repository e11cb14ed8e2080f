/* Host test of the firmware's protocol.c and mixing.h against the shared vectors in tests/vectors.
 *
 * usage: test_vectors protocol.json mixing.json; prints one summary line per file, exits 1 on any
 * mismatch (each printed).
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../imitbot/mixing.h"
#include "../imitbot/protocol.h"
#include "minijson.h"

static int failures;

#define CHECK(cond, ...)                                                                          \
    do {                                                                                          \
        if (!(cond)) {                                                                            \
            failures++;                                                                           \
            fprintf(stderr, "FAIL: " __VA_ARGS__);                                                \
            fputc('\n', stderr);                                                                  \
        }                                                                                         \
    } while (0)

static size_t unhex(const char *hex, uint8_t *out, size_t cap)
{
    size_t n = strlen(hex) / 2;
    if (n > cap) {
        fprintf(stderr, "vector of %zu bytes exceeds the %zu-byte buffer\n", n, cap);
        exit(2);
    }
    for (size_t i = 0; i < n; i++) {
        unsigned v;
        sscanf(hex + 2 * i, "%2x", &v);
        out[i] = (uint8_t)v;
    }
    return n;
}

static long num(const json *obj, const char *key)
{
    const json *v = json_get(obj, key);
    if (!v) {
        fprintf(stderr, "vector lacks \"%s\"\n", key);
        exit(2);
    }
    return (long)v->number;
}

static const char *str(const json *obj, const char *key)
{
    const json *v = json_get(obj, key);
    if (!v || v->kind != JSON_STRING) {
        fprintf(stderr, "vector lacks string \"%s\"\n", key);
        exit(2);
    }
    return v->string;
}

/* The wire-order field list of a vector <-> the message union. */
static void msg_from_fields(proto_msg_t *m, uint8_t type, uint16_t seq, const long *f)
{
    memset(m, 0, sizeof *m);
    m->type = type;
    m->seq = seq;
    switch (type) {
    case PROTO_DRIVE:
        m->u.drive.steer = (int16_t)f[0];
        m->u.drive.throttle = (uint16_t)f[1];
        break;
    case PROTO_ARM: m->u.arm.throttle = (uint16_t)f[0]; break;
    case PROTO_HELLO:
        m->u.hello.version = (uint8_t)f[0];
        m->u.hello.board = (uint8_t)f[1];
        m->u.hello.build = (uint32_t)f[2];
        break;
    case PROTO_STATUS: {
        proto_status_t *s = &m->u.status;
        s->last_seq = (uint16_t)f[0];
        s->state = (uint8_t)f[1];
        s->pwm_left = (uint8_t)f[2];
        s->pwm_right = (uint8_t)f[3];
        s->ticks_left = (uint32_t)f[4];
        s->ticks_right = (uint32_t)f[5];
        s->crc_errors = (uint16_t)f[6];
        s->stale = (uint16_t)f[7];
        s->refused = (uint16_t)f[8];
        s->uptime_ms = (uint32_t)f[9];
        break;
    }
    default: break;
    }
}

static int same_status(const proto_status_t *a, const proto_status_t *b)
{
    /* Field by field: the struct has padding that memcmp would compare too. */
    return a->last_seq == b->last_seq && a->state == b->state && a->pwm_left == b->pwm_left &&
           a->pwm_right == b->pwm_right && a->ticks_left == b->ticks_left &&
           a->ticks_right == b->ticks_right && a->crc_errors == b->crc_errors && a->stale == b->stale &&
           a->refused == b->refused && a->uptime_ms == b->uptime_ms;
}

static int same_msg(const proto_msg_t *a, const proto_msg_t *b)
{
    if (a->type != b->type || a->seq != b->seq)
        return 0;
    switch (a->type) {
    case PROTO_DRIVE:
        return a->u.drive.steer == b->u.drive.steer && a->u.drive.throttle == b->u.drive.throttle;
    case PROTO_ARM: return a->u.arm.throttle == b->u.arm.throttle;
    case PROTO_HELLO:
        return a->u.hello.version == b->u.hello.version && a->u.hello.board == b->u.hello.board &&
               a->u.hello.build == b->u.hello.build;
    case PROTO_STATUS: return same_status(&a->u.status, &b->u.status);
    default: return 1;
    }
}

static void test_protocol(const json *root)
{
    uint8_t a[600], b[600], c[600];
    size_t n_crc = 0, n_cobs = 0, n_frames = 0, n_corrupt = 0, n_seq = 0;

    CHECK(num(root, "protocol_version") == PROTO_VERSION, "protocol version differs");
    for (const json *v = json_get(root, "crc")->child; v; v = v->next, n_crc++) {
        size_t n = unhex(str(v, "data"), a, sizeof a);
        CHECK(proto_crc16(a, n) == num(v, "crc"), "crc of %s", str(v, "data"));
    }
    for (const json *v = json_get(root, "cobs")->child; v; v = v->next, n_cobs++) {
        size_t n = unhex(str(v, "raw"), a, sizeof a);
        size_t m = unhex(str(v, "encoded"), b, sizeof b);
        size_t e = proto_cobs_encode(a, n, c);
        CHECK(e == m && !memcmp(c, b, m), "cobs encode of a %zu-byte input", n);
        size_t d = proto_cobs_decode(b, m, c, sizeof c);
        CHECK(d == n && !memcmp(c, a, n), "cobs decode of a %zu-byte input", n);
    }
    for (const json *v = json_get(root, "frames")->child; v; v = v->next, n_frames++) {
        long f[10] = {0};
        int k = 0;
        for (const json *e = json_get(v, "fields")->child; e && k < 10; e = e->next)
            f[k++] = (long)e->number;
        proto_msg_t want, got;
        msg_from_fields(&want, (uint8_t)num(v, "type"), (uint16_t)num(v, "seq"), f);
        size_t m = unhex(str(v, "frame"), b, sizeof b);
        size_t e = proto_encode(&want, c);
        CHECK(e == m && !memcmp(c, b, m), "encode %s", str(v, "name"));
        CHECK(proto_decode(b, m - 1, &got) == PROTO_OK && same_msg(&got, &want), "decode %s",
              str(v, "name"));
        /* The byte-wise receiver, after leading garbage, yields the same message exactly once. */
        proto_rx_t rx;
        proto_rx_init(&rx);
        int msgs = 0, bad = 0;
        const uint8_t junk[] = {0x13, 0x37, 0x00};
        for (size_t i = 0; i < sizeof junk; i++)
            bad += proto_rx_feed(&rx, junk[i], &got) == PROTO_RX_BAD;
        for (size_t i = 0; i < m; i++) {
            int r = proto_rx_feed(&rx, b[i], &got);
            msgs += r == PROTO_RX_MSG;
            bad += r == PROTO_RX_BAD;
        }
        CHECK(msgs == 1 && bad == 1 && same_msg(&got, &want), "receive %s", str(v, "name"));
    }
    for (const json *v = json_get(root, "corrupt")->child; v; v = v->next, n_corrupt++) {
        size_t m = unhex(str(v, "frame"), b, sizeof b);
        proto_msg_t got;
        CHECK(proto_decode(b, m, &got) != PROTO_OK, "corrupt %s accepted", str(v, "name"));
    }
    for (const json *v = json_get(root, "seq")->child; v; v = v->next, n_seq++) {
        int newer = proto_seq_newer((uint16_t)num(v, "a"), (uint16_t)num(v, "b"));
        CHECK(newer == (int)num(v, "newer"), "seq %ld after %ld", num(v, "a"), num(v, "b"));
    }
    printf("protocol: %zu crc, %zu cobs, %zu frames, %zu corrupt, %zu seq vectors checked\n", n_crc, n_cobs,
           n_frames, n_corrupt, n_seq);
}

static void test_mixing(const json *root)
{
    long tol = num(root, "pwm_tolerance"), worst = 0;
    size_t n = 0;
    CHECK(num(root, "steer_scale") == (long)MIX_STEER_MAX, "steer scale differs");
    CHECK(num(root, "throttle_scale") == (long)MIX_THROTTLE_MAX, "throttle scale differs");
    CHECK(num(root, "pwm_max") == (long)MIX_PWM_MAX, "PWM maximum differs");
    CHECK(json_get(root, "turn_gain")->number == 1.0, "mixing.h assumes turn gain 1");
    for (const json *v = json_get(root, "cases")->child; v; v = v->next, n++) {
        uint8_t l, r;
        mix_q((int16_t)num(v, "steer_q"), (uint16_t)num(v, "throttle_q"), &l, &r);
        long dl = labs((long)l - num(v, "pwm_left")), dr = labs((long)r - num(v, "pwm_right"));
        worst = dl > worst ? dl : worst;
        worst = dr > worst ? dr : worst;
        CHECK(dl <= tol && dr <= tol, "mix(%ld, %ld) = (%u, %u), want (%ld, %ld)", num(v, "steer_q"),
              num(v, "throttle_q"), l, r, num(v, "pwm_left"), num(v, "pwm_right"));
    }
    printf("mixing: %zu cases checked, max |pwm - python| = %ld (tolerance %ld)\n", n, worst, tol);
}

int main(int argc, char **argv)
{
    if (argc != 3) {
        fprintf(stderr, "usage: %s protocol.json mixing.json\n", argv[0]);
        return 2;
    }
    json *proto = json_load(argv[1]), *mix = json_load(argv[2]);
    if (!proto || !mix)
        return 2;
    test_protocol(proto);
    test_mixing(mix);
    if (failures)
        printf("%d FAILED\n", failures);
    return failures ? 1 : 0;
}
