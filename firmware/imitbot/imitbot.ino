/* imitbot: the Arduino Mega 2560 motor board of the imitcli robot (protocol in docs/protocol.md).
 *
 * Takes DRIVE / ESTOP / ARM / PING frames on Serial (UART0, 115200 8N1), drives two wheels through
 * the shared steer/throttle mixing (mixing.h), counts encoder ticks on interrupts, stops the
 * motors when no valid DRIVE arrives for 250 ms, latches an e-stop until ARM with zero throttle,
 * and reports HELLO on boot (and on PING) and STATUS at 20 Hz and on every state change.
 */
#include <Arduino.h>
#include <avr/sleep.h>

#include "mixing.h"
#include "protocol.h"

/* ---- pins: the only place that knows the wiring (L298N-style driver: PWM enable + IN pair) ---- */
static const uint8_t PIN_LEFT_PWM = 5;   /* OC3A */
static const uint8_t PIN_LEFT_IN1 = 22;
static const uint8_t PIN_LEFT_IN2 = 23;
static const uint8_t PIN_RIGHT_PWM = 6;  /* OC4A */
static const uint8_t PIN_RIGHT_IN1 = 24;
static const uint8_t PIN_RIGHT_IN2 = 25;
static const uint8_t PIN_ENC_LEFT = 2;   /* INT4, rising edges */
static const uint8_t PIN_ENC_RIGHT = 3;  /* INT5, rising edges */

static const uint16_t WATCHDOG_MS = 250;
static const uint16_t STATUS_PERIOD_MS = 50;

#ifndef IMITBOT_BUILD
#define IMITBOT_BUILD 0UL
#endif

static volatile uint32_t ticks_left;
static volatile uint32_t ticks_right;

static proto_rx_t rx;
static uint8_t state = PROTO_IDLE;
static uint8_t have_seq;     /* false until the first frame after boot: any seq is then accepted */
static uint16_t last_seq;
static uint16_t board_seq;   /* our own counter for HELLO and STATUS */
static uint16_t crc_errors, stale, refused;
static uint16_t cmd_throttle; /* throttle of the last valid DRIVE, applied or not */
static uint8_t pwm_left, pwm_right;
static uint32_t last_drive_ms, last_status_ms;

static void on_tick_left() { ticks_left++; }
static void on_tick_right() { ticks_right++; }

static void count(uint16_t *counter)
{
    if (*counter != 0xFFFF)
        (*counter)++; /* saturate: a wrapped counter would hide errors */
}

static void send(proto_msg_t *msg)
{
    uint8_t frame[PROTO_MAX_FRAME + 1];
    msg->seq = board_seq++;
    Serial.write(frame, proto_encode(msg, frame));
}

static void send_hello()
{
    proto_msg_t m;
    m.type = PROTO_HELLO;
    m.u.hello.version = PROTO_VERSION;
    m.u.hello.board = PROTO_BOARD_FIRMWARE;
    m.u.hello.build = IMITBOT_BUILD;
    send(&m);
}

static void send_status()
{
    proto_msg_t m;
    m.type = PROTO_STATUS;
    proto_status_t *s = &m.u.status;
    s->last_seq = last_seq;
    s->state = state;
    s->pwm_left = pwm_left;
    s->pwm_right = pwm_right;
    noInterrupts();
    s->ticks_left = ticks_left;
    s->ticks_right = ticks_right;
    interrupts();
    s->crc_errors = crc_errors;
    s->stale = stale;
    s->refused = refused;
    s->uptime_ms = millis();
    last_status_ms = s->uptime_ms;
    send(&m);
}

static void set_state(uint8_t next)
{
    if (next == state)
        return;
    state = next;
    send_status(); /* the host sees a stop within one frame time, not one STATUS period */
}

static void drive_wheel(uint8_t pin_pwm, uint8_t pin_in1, uint8_t pin_in2, uint8_t duty)
{
    /* Wheels only run forward; duty 0 releases both inputs so the motor coasts to a stop. */
    digitalWrite(pin_in1, duty ? HIGH : LOW);
    digitalWrite(pin_in2, LOW);
    analogWrite(pin_pwm, duty);
}

static void set_motors(uint8_t left, uint8_t right)
{
    pwm_left = left;
    pwm_right = right;
    drive_wheel(PIN_LEFT_PWM, PIN_LEFT_IN1, PIN_LEFT_IN2, left);
    drive_wheel(PIN_RIGHT_PWM, PIN_RIGHT_IN1, PIN_RIGHT_IN2, right);
}

/* DRIVE and ARM obey the sequence window; ESTOP always acts; PING re-bases the window. */
static bool accept_seq(uint16_t seq)
{
    if (have_seq && !proto_seq_newer(seq, last_seq)) {
        count(&stale);
        return false;
    }
    have_seq = 1;
    last_seq = seq;
    return true;
}

static void handle(const proto_msg_t *m)
{
    switch (m->type) {
    case PROTO_ESTOP:
        if (!have_seq || proto_seq_newer(m->seq, last_seq)) {
            have_seq = 1;
            last_seq = m->seq;
        }
        set_motors(0, 0);
        cmd_throttle = 0;
        set_state(PROTO_ESTOP_LATCHED);
        break;
    case PROTO_PING:
        have_seq = 1;
        last_seq = m->seq;
        send_hello();
        break;
    case PROTO_DRIVE: {
        if (!accept_seq(m->seq))
            break;
        cmd_throttle = m->u.drive.throttle;
        if (state == PROTO_ESTOP_LATCHED)
            break;
        uint8_t l, r;
        mix_q(m->u.drive.steer, m->u.drive.throttle, &l, &r);
        set_motors(l, r);
        last_drive_ms = millis();
        set_state(PROTO_RUN);
        break;
    }
    case PROTO_ARM:
        if (!accept_seq(m->seq))
            break;
        if (m->u.arm.throttle != 0 || cmd_throttle != 0) {
            count(&refused);
            send_status();
        } else if (state == PROTO_ESTOP_LATCHED) {
            set_state(PROTO_IDLE);
        }
        break;
    default:
        break; /* HELLO and STATUS are ours to send, not to receive */
    }
}

/* Sleep until the next interrupt: a UART byte, the 1 ms timer tick, an encoder edge. The timer
 * tick bounds the watchdog's resolution to about 1 ms. (On simavr this also lets the simulator
 * skip idle cycles instead of simulating a busy poll.) */
static void idle()
{
    noInterrupts();
    if (Serial.available() > 0) {
        interrupts();
        return;
    }
    sleep_enable();
    interrupts(); /* the instruction after sei runs first: no wake-up is lost in between */
    sleep_cpu();
    sleep_disable();
}

void setup()
{
    const uint8_t outputs[] = {PIN_LEFT_PWM, PIN_LEFT_IN1, PIN_LEFT_IN2,
                               PIN_RIGHT_PWM, PIN_RIGHT_IN1, PIN_RIGHT_IN2};
    for (uint8_t i = 0; i < sizeof outputs; i++)
        pinMode(outputs[i], OUTPUT);
    set_motors(0, 0);
    pinMode(PIN_ENC_LEFT, INPUT_PULLUP);
    pinMode(PIN_ENC_RIGHT, INPUT_PULLUP);
    attachInterrupt(digitalPinToInterrupt(PIN_ENC_LEFT), on_tick_left, RISING);
    attachInterrupt(digitalPinToInterrupt(PIN_ENC_RIGHT), on_tick_right, RISING);
    proto_rx_init(&rx);
    set_sleep_mode(SLEEP_MODE_IDLE);
    Serial.begin(PROTO_BAUDRATE);
    send_hello();
    send_status();
}

void loop()
{
    while (Serial.available() > 0) {
        proto_msg_t m;
        int r = proto_rx_feed(&rx, (uint8_t)Serial.read(), &m);
        if (r == PROTO_RX_MSG)
            handle(&m);
        else if (r == PROTO_RX_BAD)
            count(&crc_errors);
    }
    uint32_t now = millis();
    if (state == PROTO_RUN && now - last_drive_ms >= WATCHDOG_MS) {
        set_motors(0, 0);
        set_state(PROTO_WATCHDOG);
    }
    if (now - last_status_ms >= STATUS_PERIOD_MS)
        send_status();
    idle();
}
