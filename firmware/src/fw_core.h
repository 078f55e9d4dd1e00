/*
 * The firmware's logic, free of AVR registers so that it compiles and is
 * unit-tested on the host (firmware/test/test_fw.c) and driven by ctypes
 * (softcath.hardware.fwlib): PID with anti-windup, fill/bleed split, the
 * safety supervisor and the message handling. main.c wires it to the ADC,
 * the timers and USART0.
 */
#ifndef SOFTCATH_FW_CORE_H
#define SOFTCATH_FW_CORE_H

#include <stdint.h>
#include <stddef.h>
#include "proto.h"

#define FW_VERSION 0x0100
#define FW_TICK_HZ 1000
/* Host link rate: 500 000 baud, exact at 16 MHz with U2X (16 MHz / 8 / (3 + 1));
 * `make BAUD=115200` builds the fallback for long cables and clone boards
 * (UBRR 16: 117 647 baud, +2.1 %). The host picks the same rate (--baud). */
#ifndef FW_BAUD
#define FW_BAUD 500000UL
#endif
#define FW_F_CPU 16000000UL
/* USART0 divisor with U2X (8 clocks a bit), rounded to the nearest */
#define FW_UBRR ((FW_F_CPU + 4UL * (FW_BAUD)) / (8UL * (FW_BAUD)) - 1UL)
#define FW_BAUD_ACTUAL (FW_F_CPU / (8UL * (FW_UBRR + 1UL)))
/* the datasheet's limit for 8N1 with U2X is about +-2 % of receiver error
 * each side; refuse to build a rate further off than 2.5 % */
_Static_assert((FW_BAUD_ACTUAL > FW_BAUD ? FW_BAUD_ACTUAL - FW_BAUD : FW_BAUD - FW_BAUD_ACTUAL)
               * 1000UL <= 25UL * FW_BAUD, "FW_BAUD is not reachable within 2.5 % at 16 MHz");
/* Until a host speaks, MSG_BOOT (INFO's payload) is announced this often (ms): it tells a host
 * that just opened the port (and reset the board) that the firmware, not the
 * bootloader, is running, and a host needs to send nothing before it. */
#define FW_ANNOUNCE_MS 100

/* Safety limits; the host cannot change them. */
#define FW_MAX_SETPOINT_DKPA 8270     /* 827 kPa, the design's working maximum (paper, sec. 2) */
#define FW_OVERPRESSURE_DKPA 9000     /* trip: above every set-point plus overshoot */
#define FW_OVERPRESSURE_TICKS 3       /* consecutive samples before a trip */
/* Heartbeat: no valid frame for this long -> vent. 240 ms so that, with up to
 * a few ms of link latency, venting starts within 250 ms of the host's last
 * frame. */
#define FW_HEARTBEAT_TIMEOUT_MS 240
/* Transducer valid band, 10-bit codes of a 5 V ADC: 0.25 V .. 4.75 V. A
 * ratiometric 0.5-4.5 V transducer never leaves it while healthy; an open
 * or shorted wire does. */
#define FW_SENSOR_LOW_CODE 51
#define FW_SENSOR_HIGH_CODE 972
#define FW_SENSOR_TICKS 3
#define FW_DEFAULT_TELEMETRY_MS 10
/* Replies (ACK, INFO) wait in a queue of FW_REPLY_QUEUE; main.c builds and
 * sends at most FW_REPLIES_PER_TICK of them per 1 ms tick, so that a burst of
 * frames that each want an answer cannot stretch a tick past its period. A
 * reply that finds the queue full is dropped and counted (telemetry
 * tx_dropped); the frame itself still takes effect. One reply a tick (at
 * most ~20 bytes) stays well inside the ~50 bytes a millisecond of the line
 * next to the telemetry. */
#define FW_REPLY_QUEUE 8
#define FW_REPLIES_PER_TICK 1

/* Gain limits. Inside them the default plant in simavr settles without a
 * limit cycle for every gain tried (docs/firmware.md, "Gain limits"): kp
 * from 0.1 to 1 permille per dkPa (0.001-0.01 duty/kPa: the top is half the
 * kp that limit-cycles with the 1-2 ms sample-to-valve delay, and below the
 * bottom a mostly integral controller oscillates), ki up to 512/65536
 * permille per dkPa per tick (0.078 duty/(kPa s)), kd up to 6 permille per
 * (dkPa per tick) (6e-5 duty/(kPa/s)). Each fits a signed 16-bit word, as
 * pid_step's 16 x 16 -> 32-bit products need. */
#define FW_KP_MIN 26L
#define FW_KP_MAX 256L
#define FW_KI_MAX 512L
#define FW_KD_MAX 1536L
/* The pressure ceiling, whatever the gains: no filling at or above
 * FW_CEILING_DKPA, 4 kPa under the working maximum, and over the
 * 2^FW_CEILING_SHIFT dkPa (51.2 kPa) below it at most a duty proportional
 * to the room left. (Gains alone cannot keep the line below 827 kPa: a step
 * to it overshoots by 2 kPa with the defaults and by up to 85 kPa with gains
 * inside the old 16-bit limits; the margin covers the ADC's 1.26 kPa steps
 * and the valve still closing.) */
#define FW_CEILING_MARGIN_DKPA 40
#define FW_CEILING_DKPA (FW_MAX_SETPOINT_DKPA - FW_CEILING_MARGIN_DKPA)
#define FW_CEILING_SHIFT 9
/* The room is judged on the pressure 2^FW_CEILING_LEAD_SHIFT = 16 ticks
 * ahead at its present rate: the fill valve's opening lags its duty by
 * ~4 ms, and a sample reaches the valve 1-2 ms after it was taken. */
#define FW_CEILING_LEAD_SHIFT 4
#define FW_DFILT_SHIFT 2              /* derivative IIR: alpha = 1/4 per tick */
/* Integral separation: integrate within +-20 kPa of the set-point, or
 * anywhere while the pressure moves slower than 2 dkPa per tick (200 kPa/s,
 * in the Q8 units of the filtered rate). */
#define FW_INTEGRAL_BAND_DKPA 200
#define FW_INTEGRAL_RATE_Q8 (2 * 256)

typedef struct {
    int32_t kp;          /* Q8.8 permille per dkPa */
    int32_t ki;          /* Q16.16 permille per dkPa per tick */
    int32_t kd;          /* Q8.8 permille per (dkPa per tick) */
    uint16_t deadband;   /* permille: |u| below it shuts both valves */
} pid_gains_t;

typedef struct {
    int32_t integ;       /* Q16.16 permille */
    int32_t dfilt;       /* filtered dp/dtick, Q8 dkPa */
    int16_t prev_p;
    uint8_t primed;
} pid_state_t;

void pid_reset(pid_state_t *s);
/* One PID step; returns the valve command u in [-1000, 1000] permille
 * (positive fills, negative bleeds). */
int16_t pid_step(const pid_gains_t *g, pid_state_t *s, int16_t sp, int16_t p);
void split_duty(int16_t u, uint16_t deadband, uint16_t *fill, uint16_t *bleed);
/* The largest fill duty (permille) the ceiling allows at pressure p (dkPa)
 * rising at rate_q8 (the PID's filtered rate, Q8 dkPa per tick). */
uint16_t fill_ceiling(int16_t p, int16_t rate_q8);
/* Transducer code (10 bit, 5 V reference) to gauge pressure in dkPa:
 * 0.5 V = 0 kPa, 4.5 V = 1034.2 kPa (ratiometric, Honeywell 0-150 psi). */
int16_t code_to_dkpa(uint16_t code);

#define FW_LATCHED (ST_ESTOP | ST_WATCHDOG | ST_OVERPRESSURE | ST_SENSOR)

typedef struct {
    uint8_t type;                 /* MSG_ACK or MSG_INFO */
    uint8_t len;
    uint8_t payload[LEN_INFO];    /* the longest reply payload */
} fw_reply_t;

typedef struct {
    pid_gains_t gains[3];
    uint8_t telemetry_period_ms;
    uint16_t sp[3];
    pid_state_t pid[3];
    int16_t p[3];
    uint16_t fill[3], bleed[3];
    uint16_t status;
    uint8_t fault_mask;
    uint8_t sensor_count[3], over_count[3];
    uint32_t tick_ms;
    uint16_t since_host_ms;
    uint16_t rx_msg_errors;
    uint8_t last_host_seq;
    uint8_t tx_seq;
    uint16_t stick[2];
    uint8_t load_pct, load_max_pct;
    uint8_t telemetry_countdown;
    fw_reply_t replies[FW_REPLY_QUEUE];
    uint8_t reply_head, reply_count;
    uint16_t tx_dropped;
    uint16_t trip_dkpa;  /* over-pressure trip in force: FW_OVERPRESSURE_DKPA, or lower
                            for a bring-up test (CONFIG), until RESET or a reboot */
    proto_rx_t rx;
} fw_t;

/* sizeof(fw_t), for hosts that allocate one (softcath.hardware.fwlib). */
extern const uint16_t fw_state_size;

void fw_init(fw_t *fw, uint8_t wdt_reset);
void fw_default_gains(pid_gains_t *g);
/* Feed one received byte. When it completes a frame, the frame takes effect
 * and its answer, if it needs one, joins the reply queue. Returns 1 when the
 * byte completed a valid frame. */
int fw_rx_byte(fw_t *fw, uint8_t byte);
/* Handle one decoded frame (type, seq, payload). */
void fw_handle(fw_t *fw, const uint8_t *frame, uint8_t len);
/* The oldest queued reply as a wire frame in out (its length), or 0 when
 * none waits; it leaves the queue. */
size_t fw_next_reply(fw_t *fw, uint8_t *out, size_t cap);
/* One 1 kHz control tick with fresh ADC codes: adc[0..2] transducers R, G, B,
 * adc[3..4] thumb-stick axes. Updates fw->fill / fw->bleed. */
void fw_tick(fw_t *fw, const uint16_t adc[5]);
/* The telemetry frame if one is due after this tick (else 0). */
size_t fw_telemetry_if_due(fw_t *fw, uint8_t *out, size_t cap);
size_t fw_telemetry(fw_t *fw, uint8_t *out, size_t cap);
void fw_set_load(fw_t *fw, uint8_t pct);

#endif
