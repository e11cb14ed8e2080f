/* Steer/throttle -> wheel PWM, the fixed-point mirror of imitcli/mixing.py:mix (turn gain 1).
 *
 * left = t (1 + s), right = t (1 - s), both scaled down together so the faster wheel is at most 1;
 * wheels never reverse, so throttle 0 always stands still. Checked against tests/vectors/mixing.json.
 */
#ifndef IMITBOT_MIXING_H
#define IMITBOT_MIXING_H

#include <stdint.h>

/* 32-bit unsigned on both the AVR and the host, so the test computes exactly what the board does. */
#define MIX_STEER_MAX ((uint32_t)32767)    /* steer_q / 32767 = steer in [-1, 1] */
#define MIX_THROTTLE_MAX ((uint32_t)65535) /* throttle_q / 65535 = throttle in [0, 1] */
#define MIX_PWM_MAX ((uint32_t)255)

/* A wheel speed in throttle units (0..65535) to a PWM duty (0..255), rounded. */
static inline uint8_t mix_to_pwm(uint32_t speed_q)
{
    return (uint8_t)((speed_q * MIX_PWM_MAX + MIX_THROTTLE_MAX / 2) / MIX_THROTTLE_MAX);
}

static inline void mix_q(int16_t steer_q, uint16_t throttle_q, uint8_t *pwm_left, uint8_t *pwm_right)
{
    int32_t s = steer_q < -32767 ? -32767 : steer_q;
    uint32_t a = (uint32_t)(s < 0 ? -s : s);
    uint32_t t = throttle_q;
    /* t * (32767 + a) <= 65535 * 65534 still fits in 32 bits. */
    uint32_t fast = (t * (MIX_STEER_MAX + a) + MIX_STEER_MAX / 2) / MIX_STEER_MAX;
    uint32_t slow = (t * (MIX_STEER_MAX - a) + MIX_STEER_MAX / 2) / MIX_STEER_MAX;
    if (fast > MIX_THROTTLE_MAX) {
        /* Scaled down so the fast wheel is 1: slow / fast = (1 - |s|) / (1 + |s|), whatever t is. */
        slow = (MIX_THROTTLE_MAX * (MIX_STEER_MAX - a) + (MIX_STEER_MAX + a) / 2) / (MIX_STEER_MAX + a);
        fast = MIX_THROTTLE_MAX;
    }
    /* A positive steer turns right: the left wheel runs faster. */
    *pwm_left = mix_to_pwm(s >= 0 ? fast : slow);
    *pwm_right = mix_to_pwm(s >= 0 ? slow : fast);
}

#endif
