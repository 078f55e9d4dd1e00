/* The firmware's logic: PID, valve split, safety supervisor, message handling. */
#include "fw_core.h"

const uint16_t fw_state_size = sizeof(fw_t);

static int32_t clamp32(int32_t v, int32_t lo, int32_t hi)
{
    return v < lo ? lo : (v > hi ? hi : v);
}

/* Arithmetic shift right (floor division by 2^n). GCC, which builds both
 * the AVR and the host versions, defines >> on negative numbers as sign
 * extension; inlined with a constant n it compiles to byte moves and a few
 * shifts, where a loop over n cost ~20 % of a tick. */
#define asr(v, n) ((int32_t)(v) >> (n))

void pid_reset(pid_state_t *s)
{
    s->integ = 0;
    s->dfilt = 0;
    s->prev_p = 0;
    s->primed = 0;
}

/* 16 x 16 -> 32-bit signed products: avr-gcc's __mulhisi3 costs about a
 * third of a full 32 x 32 multiply, and every factor here fits 16 bits (the
 * gains are limited to FW_*_MAX, errors to +-10342 dkPa, the filtered rate
 * to +-32512). */
static inline int32_t mul16(int16_t a, int16_t b)
{
    return (int32_t)a * b;
}

int16_t pid_step(const pid_gains_t *g, pid_state_t *s, int16_t sp, int16_t p)
{
    int16_t e = (int16_t)(sp - p);
    if (!s->primed) {
        s->prev_p = p;
        s->primed = 1;
    }
    /* Derivative on the measurement (no kick when the set-point steps),
     * low-pass filtered against ADC quantization. */
    int32_t dp = clamp32((int32_t)p - s->prev_p, -127, 127) * 256;
    s->prev_p = p;
    s->dfilt += asr(dp - s->dfilt, FW_DFILT_SHIFT);
    int32_t pterm = asr(mul16(e, (int16_t)g->kp), 8);
    int32_t dterm = -asr(mul16((int16_t)s->dfilt, (int16_t)g->kd), 16);
    int32_t u = pterm + asr(s->integ, 16) + dterm;
    /* Anti-windup, twice over: the integrator does not grow while the output
     * is saturated in the direction the error pushes (conditional
     * integration), nor while a large error is still being closed quickly
     * (integral separation: in a step the P term does the work, and an
     * integral gathered on the way overshoots at the end). A large error
     * that does not move -- a leak, a stuck valve -- is integrated away. */
    uint8_t near = e < FW_INTEGRAL_BAND_DKPA && e > -FW_INTEGRAL_BAND_DKPA;
    uint8_t still = s->dfilt < FW_INTEGRAL_RATE_Q8 && s->dfilt > -FW_INTEGRAL_RATE_Q8;
    if (!((u >= 1000 && e > 0) || (u <= -1000 && e < 0)) && (near || still)) {
        s->integ = clamp32(s->integ + mul16(e, (int16_t)g->ki), -1000L * 65536, 1000L * 65536);
        u = pterm + asr(s->integ, 16) + dterm;
    }
    return (int16_t)clamp32(u, -1000, 1000);
}

void split_duty(int16_t u, uint16_t deadband, uint16_t *fill, uint16_t *bleed)
{
    if (u > 0 && (uint16_t)u > deadband) {
        *fill = (uint16_t)u;
        *bleed = 0;
    } else if (u < 0 && (uint16_t)(-u) > deadband) {
        *fill = 0;
        *bleed = (uint16_t)(-u);
    } else {
        *fill = 0;
        *bleed = 0;
    }
}

static inline __attribute__((always_inline)) uint16_t ceiling(int16_t p, int16_t rate_q8)
{
    /* where the pressure will be once a shut fill valve has stopped flowing:
     * 2^FW_CEILING_LEAD_SHIFT ticks ahead at the filtered rate (Q8 dkPa per
     * tick, at most 127 dkPa) -- shifts only, the tick's budget is tight */
    int16_t ahead = rate_q8 > 0 ? (int16_t)(rate_q8 >> (8 - FW_CEILING_LEAD_SHIFT)) : 0;
    int16_t room = (int16_t)(FW_CEILING_DKPA - p - ahead);
    if (room >= (1 << FW_CEILING_SHIFT))
        return 1000;
    if (room <= 0)
        return 0;
    return (uint16_t)asr(mul16(room, 1000), FW_CEILING_SHIFT);
}

uint16_t fill_ceiling(int16_t p, int16_t rate_q8)
{
    return ceiling(p, rate_q8);
}

/* Below this pressure no rate can reach the ceiling within the lead (the
 * filtered rate is at most 127 dkPa a tick): skip the arithmetic there. */
#define CEILING_FROM_DKPA \
    (FW_CEILING_DKPA - (1 << FW_CEILING_SHIFT) - (127 << FW_CEILING_LEAD_SHIFT))

int16_t code_to_dkpa(uint16_t code)
{
    /* p = (V - 0.5 V) / 4 V * 1034.2 kPa with V = code * 5 V / 1024 (datasheet
     * ADC transfer): p_dkPa = (5 code - 512) * 10342 / 4096. */
    int16_t x = (int16_t)(code * 5u) - 512;
    return (int16_t)asr(mul16(x, 10342) + 2048, 12);
}

void fw_default_gains(pid_gains_t *g)
{
    /* Tuned on the default plant (softcath.hardware.plant) in simavr, where
     * sampling, computing and the PWM update put 1-2 ms between a sample and
     * its effect: kp 0.004 duty/kPa, ki 0.03 duty/(kPa s) inside the
     * integral band, kd 1.5e-5 duty/(kPa/s), deadband 1 %. A kp of 0.02 is
     * faster without that delay but limit-cycles with it; docs/firmware.md
     * has the steps it was tuned on. */
    g->kp = 102;
    g->ki = 197;
    g->kd = 384;
    g->deadband = 10;
}

static void vent(fw_t *fw)
{
    for (uint8_t i = 0; i < 3; i++) {
        fw->fill[i] = 0;
        fw->bleed[i] = 1000;
        fw->sp[i] = 0;
        pid_reset(&fw->pid[i]);
    }
    fw->status |= ST_VENTING;
}

void fw_init(fw_t *fw, uint8_t wdt_reset)
{
    uint8_t *raw = (uint8_t *)fw;
    for (size_t i = 0; i < sizeof *fw; i++)
        raw[i] = 0;
    for (uint8_t i = 0; i < 3; i++)
        fw_default_gains(&fw->gains[i]);
    fw->telemetry_period_ms = FW_DEFAULT_TELEMETRY_MS;
    fw->telemetry_countdown = FW_DEFAULT_TELEMETRY_MS;
    fw->trip_dkpa = FW_OVERPRESSURE_DKPA;
    proto_rx_init(&fw->rx);
    if (wdt_reset)
        fw->status |= ST_WDT_RESET;
    vent(fw); /* until a host speaks, every muscle is open to the atmosphere */
}

/* Queue a reply; when the queue is full it is dropped and counted. */
static void reply(fw_t *fw, uint8_t type, const uint8_t *payload, uint8_t len)
{
    if (fw->reply_count >= FW_REPLY_QUEUE) {
        fw->tx_dropped++;
        return;
    }
    fw_reply_t *r = &fw->replies[(uint8_t)(fw->reply_head + fw->reply_count) % FW_REPLY_QUEUE];
    fw->reply_count++;
    r->type = type;
    r->len = len;
    for (uint8_t i = 0; i < len; i++)
        r->payload[i] = payload[i];
}

size_t fw_next_reply(fw_t *fw, uint8_t *out, size_t cap)
{
    if (!fw->reply_count)
        return 0;
    const fw_reply_t *r = &fw->replies[fw->reply_head];
    fw->reply_head = (uint8_t)((fw->reply_head + 1) % FW_REPLY_QUEUE);
    fw->reply_count--;
    return proto_build(r->type, fw->tx_seq++, r->payload, r->len, out, cap);
}

static void ack(fw_t *fw, uint8_t host_seq, uint8_t type, uint8_t result)
{
    uint8_t pl[LEN_ACK_SETPOINT];
    pl[0] = host_seq;
    pl[1] = type;
    pl[2] = result;
    if (type == MSG_SETPOINT) {
        for (uint8_t i = 0; i < 3; i++)
            put_u16(pl + 3 + 2 * i, fw->sp[i]);
        reply(fw, MSG_ACK, pl, LEN_ACK_SETPOINT);
        return;
    }
    reply(fw, MSG_ACK, pl, LEN_ACK);
}

static void host_alive(fw_t *fw, uint8_t seq)
{
    fw->since_host_ms = 0;
    fw->last_host_seq = seq;
    if (!(fw->status & ST_HOST_SEEN)) {
        fw->status |= ST_HOST_SEEN;
        if (!(fw->status & FW_LATCHED))
            fw->status &= (uint16_t)~ST_VENTING; /* regulate at 0 from now on */
    }
}

static void info_payload(const fw_t *fw, uint8_t *info)
{
    info[INFO_PROTO_VERSION] = PROTO_VERSION;
    put_u16(info + INFO_FW_VERSION, FW_VERSION);
    put_u16(info + INFO_MAX_SETPOINT, FW_MAX_SETPOINT_DKPA);
    put_u16(info + INFO_OVERPRESSURE, fw->trip_dkpa);
    put_u16(info + INFO_HEARTBEAT_MS, FW_HEARTBEAT_TIMEOUT_MS);
    put_u16(info + INFO_TICK_HZ, FW_TICK_HZ);
    info[INFO_TELEMETRY_MS] = fw->telemetry_period_ms;
    put_u16(info + INFO_BAUD_DIV100, (uint16_t)(FW_BAUD / 100));
}

/* Out of line for the same reason as rx_finish (proto.c): fw_rx_byte runs
 * for every received byte and must not pay fw_handle's register saves. */
__attribute__((noinline))
void fw_handle(fw_t *fw, const uint8_t *frame, uint8_t len)
{
    uint8_t type = frame[0], seq = frame[1];
    const uint8_t *pl = frame + PROTO_HEADER;
    uint8_t n = (uint8_t)(len - PROTO_HEADER);
    switch (type) {
    case MSG_SETPOINT:
    case MSG_SETPOINT_STREAM: {
        if (n != LEN_SETPOINT)
            break;
        host_alive(fw, seq);
        /* the streamed form saves an ACK per frame (at a 200 Hz host loop,
         * building and sending them cost ~3 % of the CPU) */
        uint8_t quiet = type == MSG_SETPOINT_STREAM;
        if (fw->status & FW_LATCHED) {
            if (!quiet)
                ack(fw, seq, type, ACK_REFUSED);
            return;
        }
        uint8_t clamped = 0;
        for (uint8_t i = 0; i < 3; i++) {
            uint16_t v = get_u16(pl + 2 * i);
            if (v > FW_MAX_SETPOINT_DKPA) {
                v = FW_MAX_SETPOINT_DKPA;
                clamped = 1;
            }
            fw->sp[i] = v;
        }
        if (clamped)
            fw->status |= ST_CLAMPED;
        else
            fw->status &= (uint16_t)~ST_CLAMPED;
        if (!quiet)
            ack(fw, seq, type, clamped ? ACK_CLAMPED : ACK_OK);
        return;
    }
    case MSG_GAINS: {
        if (n != LEN_GAINS)
            break;
        uint8_t m = pl[0];
        int32_t kp = (int32_t)get_u32(pl + 1), ki = (int32_t)get_u32(pl + 5);
        int32_t kd = (int32_t)get_u32(pl + 9);
        uint16_t db = get_u16(pl + 13);
        host_alive(fw, seq);
        if ((m > 2 && m != 0xFF) || kp < FW_KP_MIN || kp > FW_KP_MAX || ki < 0 || ki > FW_KI_MAX ||
            kd < 0 || kd > FW_KD_MAX || db > 1000) {
            fw->rx_msg_errors++;
            ack(fw, seq, type, ACK_BAD_PAYLOAD);
            return;
        }
        for (uint8_t i = 0; i < 3; i++) {
            if (m == 0xFF || m == i) {
                fw->gains[i].kp = kp;
                fw->gains[i].ki = ki;
                fw->gains[i].kd = kd;
                fw->gains[i].deadband = db;
                pid_reset(&fw->pid[i]);
            }
        }
        ack(fw, seq, type, ACK_OK);
        return;
    }
    case MSG_HEARTBEAT:
        if (n != 0)
            break;
        host_alive(fw, seq);
        return;
    case MSG_ESTOP:
        if (n != 0)
            break;
        host_alive(fw, seq);
        fw->status |= ST_ESTOP;
        vent(fw);
        ack(fw, seq, type, ACK_OK);
        return;
    case MSG_RESET:
        if (n != 0)
            break;
        host_alive(fw, seq);
        fw->status &= (uint16_t)~(FW_LATCHED | ST_VENTING | ST_CLAMPED | ST_WDT_RESET |
                                  ST_OVERRUN);
        fw->fault_mask = 0;
        fw->load_max_pct = 0;
        fw->trip_dkpa = FW_OVERPRESSURE_DKPA;
        for (uint8_t i = 0; i < 3; i++) {
            fw->sp[i] = 0;
            fw->sensor_count[i] = fw->over_count[i] = 0;
            pid_reset(&fw->pid[i]);
        }
        ack(fw, seq, type, ACK_OK);
        return;
    case MSG_CONFIG:
        if (n != LEN_CONFIG && n != LEN_CONFIG_TRIP)
            break;
        host_alive(fw, seq);
        if (n == LEN_CONFIG_TRIP) {
            /* a lower over-pressure trip, to test the trip on a bench below
             * the reservoir's pressure; never above the built-in one */
            uint16_t trip = get_u16(pl + 1);
            if (trip == 0 || trip > FW_OVERPRESSURE_DKPA) {
                fw->rx_msg_errors++;
                ack(fw, seq, type, ACK_BAD_PAYLOAD);
                return;
            }
            fw->trip_dkpa = trip;
        }
        fw->telemetry_period_ms = pl[0];
        fw->telemetry_countdown = pl[0];
        ack(fw, seq, type, ACK_OK);
        return;
    case MSG_HELLO: {
        if (n != 0)
            break;
        host_alive(fw, seq);
        uint8_t info[LEN_INFO];
        info_payload(fw, info);
        reply(fw, MSG_INFO, info, LEN_INFO);
        return;
    }
    default:
        fw->rx_msg_errors++;
        ack(fw, seq, type, ACK_UNKNOWN);
        return;
    }
    /* a known type with the wrong payload length */
    fw->rx_msg_errors++;
    ack(fw, seq, type, ACK_BAD_PAYLOAD);
}

int fw_rx_byte(fw_t *fw, uint8_t byte)
{
    if (!proto_rx_feed(&fw->rx, byte))
        return 0;
    fw_handle(fw, fw->rx.frame, fw->rx.frame_len);
    return 1;
}

static void trip(fw_t *fw, uint16_t flag)
{
    fw->status |= flag;
    vent(fw);
}

void fw_tick(fw_t *fw, const uint16_t adc[5])
{
    fw->tick_ms++;
    if (fw->since_host_ms < 0xFFFF)
        fw->since_host_ms++;
    fw->stick[0] = adc[3];
    fw->stick[1] = adc[4];

    for (uint8_t i = 0; i < 3; i++) {
        uint16_t code = adc[i];
        fw->p[i] = code_to_dkpa(code);
        if (code < FW_SENSOR_LOW_CODE || code > FW_SENSOR_HIGH_CODE) {
            if (fw->sensor_count[i] < 255)
                fw->sensor_count[i]++;
            if (fw->sensor_count[i] >= FW_SENSOR_TICKS) {
                fw->fault_mask |= (uint8_t)(1u << i);
                trip(fw, ST_SENSOR);
            }
            continue; /* an out-of-band sample says nothing about pressure */
        }
        fw->sensor_count[i] = 0;
        if (fw->p[i] > (int16_t)fw->trip_dkpa) {
            if (fw->over_count[i] < 255)
                fw->over_count[i]++;
            if (fw->over_count[i] >= FW_OVERPRESSURE_TICKS) {
                fw->fault_mask |= (uint8_t)(1u << (i + 3));
                trip(fw, ST_OVERPRESSURE);
            }
        } else {
            fw->over_count[i] = 0;
        }
    }

    if ((fw->status & ST_HOST_SEEN) && fw->since_host_ms >= FW_HEARTBEAT_TIMEOUT_MS &&
        !(fw->status & ST_WATCHDOG))
        trip(fw, ST_WATCHDOG);

    if ((fw->status & FW_LATCHED) || !(fw->status & ST_HOST_SEEN)) {
        vent(fw);
        return;
    }
    fw->status &= (uint16_t)~ST_VENTING;
    for (uint8_t i = 0; i < 3; i++) {
        int16_t u = pid_step(&fw->gains[i], &fw->pid[i], (int16_t)fw->sp[i], fw->p[i]);
        split_duty(u, fw->gains[i].deadband, &fw->fill[i], &fw->bleed[i]);
        if (fw->fill[i] && fw->p[i] >= CEILING_FROM_DKPA) {
            uint16_t cap = ceiling(fw->p[i], (int16_t)fw->pid[i].dfilt);
            if (fw->fill[i] > cap)
                fw->fill[i] = cap;
        }
    }
}

void fw_set_load(fw_t *fw, uint8_t pct)
{
    fw->load_pct = pct;
    if (pct > fw->load_max_pct)
        fw->load_max_pct = pct;
    if (pct >= 100)
        fw->status |= ST_OVERRUN;
}

size_t fw_telemetry(fw_t *fw, uint8_t *out, size_t cap)
{
    uint8_t t[LEN_TELEMETRY];
    uint8_t worst = 0;
    put_u32(t + TEL_TICK_MS, fw->tick_ms);
    for (uint8_t i = 0; i < 3; i++) {
        put_u16(t + TEL_P_DKPA + 2 * i, (uint16_t)fw->p[i]);
        put_u16(t + TEL_SP_DKPA + 2 * i, fw->sp[i]);
        put_u16(t + TEL_FILL + 2 * i, fw->fill[i]);
        put_u16(t + TEL_BLEED + 2 * i, fw->bleed[i]);
        if (fw->sensor_count[i] > worst)
            worst = fw->sensor_count[i];
    }
    put_u16(t + TEL_STATUS, fw->status);
    t[TEL_FAULT_MASK] = fw->fault_mask;
    put_u16(t + TEL_RX_OK, fw->rx.ok);
    put_u16(t + TEL_RX_CRC, fw->rx.crc_errors);
    put_u16(t + TEL_RX_FRAME, fw->rx.frame_errors);
    put_u16(t + TEL_RX_MSG, fw->rx_msg_errors);
    t[TEL_LAST_SEQ] = fw->last_host_seq;
    put_u16(t + TEL_STICK, fw->stick[0]);
    put_u16(t + TEL_STICK + 2, fw->stick[1]);
    put_u16(t + TEL_SINCE_HOST, fw->since_host_ms);
    t[TEL_LOAD] = fw->load_pct;
    t[TEL_LOAD_MAX] = fw->load_max_pct;
    t[TEL_ADC_FAULTS] = worst;
    put_u16(t + TEL_TX_DROPPED, fw->tx_dropped);
    return proto_build(MSG_TELEMETRY, fw->tx_seq++, t, LEN_TELEMETRY, out, cap);
}

size_t fw_telemetry_if_due(fw_t *fw, uint8_t *out, size_t cap)
{
    /* Until a host speaks: no telemetry, only MSG_BOOT every FW_ANNOUNCE_MS
     * (from the first tick), so that a host that opened the port -- and so
     * reset the board into its bootloader -- learns that the firmware runs
     * without sending a byte to the bootloader, and a host that opened the
     * port late (its input flushed) still hears it. */
    if (!(fw->status & ST_HOST_SEEN)) {
        if (fw->tick_ms % FW_ANNOUNCE_MS != 1)
            return 0;
        uint8_t info[LEN_INFO];
        info_payload(fw, info);
        return proto_build(MSG_BOOT, fw->tx_seq++, info, LEN_INFO, out, cap);
    }
    if (fw->telemetry_period_ms == 0)
        return 0;
    if (--fw->telemetry_countdown > 0)
        return 0;
    fw->telemetry_countdown = fw->telemetry_period_ms;
    return fw_telemetry(fw, out, cap);
}
