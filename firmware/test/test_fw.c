/*
 * Host unit tests of the firmware logic (fw_core.c, proto.c).
 *   test_fw VECTORS_FILE
 * Prints one line per failed check and exits non-zero if any failed.
 */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fw_core.h"

static int checks, failures;
#define CHECK(cond, ...) do { checks++; if (!(cond)) { failures++; \
    printf("FAIL %s:%d: ", __FILE__, __LINE__); printf(__VA_ARGS__); printf("\n"); } } while (0)

static size_t unhex(const char *s, uint8_t *out, size_t cap)
{
    size_t n = 0;
    if (!strcmp(s, "-"))
        return 0;
    while (s[0] && s[1] && n < cap) {
        unsigned v;
        sscanf(s, "%2x", &v);
        out[n++] = (uint8_t)v;
        s += 2;
    }
    return n;
}

static void test_vectors(const char *path)
{
    FILE *f = fopen(path, "r");
    CHECK(f != NULL, "cannot open %s", path);
    if (!f)
        return;
    char line[4096], kind[16], a[1024], b[1024], c[1024], d[1024];
    int crc_n = 0, cobs_n = 0, frame_n = 0;
    while (fgets(line, sizeof line, f)) {
        if (line[0] == '#' || line[0] == '\n')
            continue;
        static uint8_t x[600], y[600], z[600];
        if (sscanf(line, "%15s", kind) != 1)
            continue;
        if (!strcmp(kind, "crc") && sscanf(line, "%*s %1023s %1023s", a, b) == 2) {
            size_t n = unhex(a, x, sizeof x);
            unsigned want = (unsigned)strtoul(b, NULL, 16);
            CHECK(proto_crc16(x, n) == want, "crc of %s: got %04x want %04x", a,
                  proto_crc16(x, n), want);
            crc_n++;
        } else if (!strcmp(kind, "cobs") && sscanf(line, "%*s %1023s %1023s", a, b) == 2) {
            size_t n = unhex(a, x, sizeof x), m = unhex(b, y, sizeof y);
            int e = proto_cobs_encode(x, n, z, sizeof z);
            CHECK(e == (int)m && !memcmp(z, y, m), "cobs encode of %.40s", a);
            int dd = proto_cobs_decode(y, m, z, sizeof z);
            CHECK(dd == (int)n && !memcmp(z, x, n), "cobs decode of %.40s", b);
            /* too small an output buffer is refused, never overrun */
            if (m > 1)
                CHECK(proto_cobs_encode(x, n, z, m - 1) < 0, "cobs encode into %zu bytes", m - 1);
            cobs_n++;
        } else if (!strcmp(kind, "frame") &&
                   sscanf(line, "%*s %1023s %1023s %1023s %1023s", a, b, c, d) == 4) {
            uint8_t type = (uint8_t)strtoul(a, NULL, 16), seq = (uint8_t)strtoul(b, NULL, 16);
            size_t n = unhex(c, x, sizeof x), m = unhex(d, y, sizeof y);
            size_t got = proto_build(type, seq, x, n, z, sizeof z);
            CHECK(got == m && !memcmp(z, y, m), "frame build type %02x seq %02x", type, seq);
            proto_rx_t rx;
            proto_rx_init(&rx);
            int done = 0;
            for (size_t i = 0; i < m; i++)
                done += proto_rx_feed(&rx, y[i]);
            CHECK(done == 1 && rx.frame[0] == type && rx.frame[1] == seq &&
                  rx.frame_len == n + 2 && !memcmp(rx.frame + 2, x, n),
                  "frame parse type %02x seq %02x", type, seq);
            frame_n++;
        }
    }
    fclose(f);
    CHECK(crc_n >= 2 && cobs_n >= 10 && frame_n >= 8, "vectors: %d crc, %d cobs, %d frames",
          crc_n, cobs_n, frame_n);
}

static void test_crc_table(void)
{
    int bad = 0;
    for (int i = 0; i < 256; i++)
        bad += proto_crc_table[i] != proto_crc16_update(0, (uint8_t)i);
    CHECK(bad == 0, "%d CRC table entries differ from the bitwise definition", bad);
    /* and the table-driven CRC equals the bitwise one on a long input */
    uint8_t data[300];
    uint16_t bitwise = 0xFFFF;
    for (int i = 0; i < 300; i++) {
        data[i] = (uint8_t)(i * 37 + 11);
        bitwise = proto_crc16_update(bitwise, data[i]);
    }
    CHECK(proto_crc16(data, sizeof data) == bitwise, "table CRC != bitwise CRC");
}

static void test_rx_errors(void)
{
    proto_rx_t rx;
    proto_rx_init(&rx);
    uint8_t frame[80];
    uint8_t pl[6] = {1, 2, 3, 4, 5, 6};
    size_t n = proto_build(MSG_SETPOINT, 5, pl, 6, frame, sizeof frame);
    /* a flipped bit: CRC error (the COBS structure survives a payload flip) */
    frame[4] ^= 0x10;
    int got = 0;
    for (size_t i = 0; i < n; i++)
        got += proto_rx_feed(&rx, frame[i]);
    CHECK(got == 0 && rx.crc_errors == 1, "bit flip: got %d frames, %u crc errors", got,
          rx.crc_errors);
    /* oversized: 100 non-zero bytes then a delimiter -> one frame error */
    for (int i = 0; i < 100; i++)
        proto_rx_feed(&rx, 0x55);
    proto_rx_feed(&rx, 0);
    CHECK(rx.frame_errors == 1, "oversize: %u frame errors", rx.frame_errors);
    /* too short: a 2-byte decoded frame */
    uint8_t shortf[] = {0x03, 0x01, 0x02, 0x00};
    for (size_t i = 0; i < sizeof shortf; i++)
        proto_rx_feed(&rx, shortf[i]);
    CHECK(rx.frame_errors == 2, "short: %u frame errors", rx.frame_errors);
    /* the next good frame still parses */
    frame[4] ^= 0x10;
    got = 0;
    for (size_t i = 0; i < n; i++)
        got += proto_rx_feed(&rx, frame[i]);
    CHECK(got == 1 && rx.ok == 1, "good frame after garbage");
}

static void test_pid(void)
{
    pid_gains_t g = {.kp = 512, .ki = 0, .kd = 0, .deadband = 0};
    pid_state_t s;
    pid_reset(&s);
    /* P only: 2 permille per dkPa; 100 dkPa of error -> 200 permille */
    CHECK(pid_step(&g, &s, 1000, 900) == 200, "P term");
    CHECK(pid_step(&g, &s, 1000, 1100) == -200, "P term, negative");
    CHECK(pid_step(&g, &s, 8000, 0) == 1000, "saturates at +1000");
    CHECK(pid_step(&g, &s, 0, 8000) == -1000, "saturates at -1000");

    /* Anti-windup: saturated for 1 s with a large integral gain; once the
     * error reverses, the output must leave saturation at once instead of
     * unwinding a huge integral. */
    g.ki = 20000;
    pid_reset(&s);
    for (int i = 0; i < 1000; i++)
        pid_step(&g, &s, 8000, 0);
    CHECK(s.integ <= 1000L * 65536, "integral bounded: %ld", (long)s.integ);
    int16_t u = pid_step(&g, &s, 1000, 1100);
    CHECK(u < 1000, "leaves saturation when the error reverses: u = %d", u);
    CHECK(s.integ < 1000L * 65536 / 2, "integral did not wind up while saturated: %ld",
          (long)s.integ);

    /* integral action: a constant small error integrates at ki * e per tick */
    g.kp = 0; g.ki = 32767; /* ~0.5 permille per dkPa per tick */
    pid_reset(&s);
    pid_step(&g, &s, 10, 0);
    CHECK(pid_step(&g, &s, 10, 0) == 9, "integral: 2 ticks x 10 dkPa x 0.49998 (floor)");

    /* derivative on measurement: a rising pressure gives a negative term, a
     * set-point step alone gives none */
    g.ki = 0; g.kd = 256 * 10;
    pid_reset(&s);
    pid_step(&g, &s, 0, 0);
    CHECK(pid_step(&g, &s, 5000, 0) == 0, "no derivative kick from a set-point step");
    int16_t d = pid_step(&g, &s, 5000, 40);
    CHECK(d < 0, "derivative opposes a rising pressure: %d", d);

    uint16_t fill, bleed;
    split_duty(300, 10, &fill, &bleed);
    CHECK(fill == 300 && bleed == 0, "split positive");
    split_duty(-300, 10, &fill, &bleed);
    CHECK(fill == 0 && bleed == 300, "split negative");
    split_duty(8, 10, &fill, &bleed);
    CHECK(fill == 0 && bleed == 0, "deadband shuts both");

    /* the pressure ceiling: full fill a band below FW_CEILING_DKPA (4 kPa under
     * 827 kPa), none at or above it, the room left in proportion in between */
    const int16_t top = FW_CEILING_DKPA, band = 1 << FW_CEILING_SHIFT;
    CHECK(top == 8270 - 40, "ceiling at 823 kPa");
    CHECK(fill_ceiling(top - band, 0) == 1000 && fill_ceiling(0, 0) == 1000,
          "no cap below the band");
    CHECK(fill_ceiling(top - band / 2, 0) == 500, "half way: %u", fill_ceiling(top - band / 2, 0));
    CHECK(fill_ceiling(top, 0) == 0 && fill_ceiling(9000, 0) == 0, "no fill at or above the top");
    /* rising at 8 dkPa a tick, 2^FW_CEILING_LEAD_SHIFT ticks ahead is that much higher */
    int16_t lead = 8 << FW_CEILING_LEAD_SHIFT;
    CHECK(fill_ceiling(top - band / 2 - lead, 8 * 256) == 500, "judged ahead: %u",
          fill_ceiling(top - band / 2 - lead, 8 * 256));
    CHECK(fill_ceiling(top - band / 2, -8 * 256) == 500, "a falling pressure is not projected");
}

static void test_transfer(void)
{
    /* 0.5 V -> 0 kPa, 4.5 V -> 1034.2 kPa; codes = V * 1024 / 5 (datasheet) */
    CHECK(code_to_dkpa(102) >= -13 && code_to_dkpa(102) <= 0, "0.5 V: %d", code_to_dkpa(102));
    CHECK(code_to_dkpa(922) >= 10342 - 13 && code_to_dkpa(922) <= 10342 + 13,
          "4.5 V: %d", code_to_dkpa(922));
    /* 689.4 kPa -> 0.5 + 4 * 689.4 / 1034.2 V = 3.1664 V -> code 648 */
    int p = code_to_dkpa(648);
    CHECK(p > 6894 - 13 && p < 6894 + 13, "689.4 kPa: %d", p);
}

static size_t send(fw_t *fw, uint8_t type, uint8_t seq, const uint8_t *pl, size_t len,
                   uint8_t *reply)
{
    uint8_t frame[80];
    size_t n = proto_build(type, seq, pl, len, frame, sizeof frame);
    for (size_t i = 0; i < n; i++)
        fw_rx_byte(fw, frame[i]);
    return fw_next_reply(fw, reply, 80);
}

/* decode a reply frame into its raw form (type, seq, payload) */
static int decode(const uint8_t *wire, size_t n, uint8_t *raw)
{
    return proto_cobs_decode(wire, n - 1, raw, 80) - 2;
}

static void test_safety(void)
{
    static fw_t fw;
    uint8_t reply[80], raw[80];
    uint16_t adc[5] = {102, 102, 102, 512, 512};
    fw_init(&fw, 0);
    fw_tick(&fw, adc);
    CHECK(fw.bleed[0] == 1000 && fw.fill[0] == 0, "vented before the host speaks");
    /* before a host speaks: INFO announced at tick 1 and every FW_ANNOUNCE_MS, nothing else */
    size_t a = fw_telemetry_if_due(&fw, reply, sizeof reply);
    CHECK(a > 0 && decode(reply, a, raw) == LEN_INFO + 2 && raw[0] == MSG_BOOT,
          "the boot hello announced at the first tick");
    fw_tick(&fw, adc);
    CHECK(fw_telemetry_if_due(&fw, reply, sizeof reply) == 0, "no telemetry before the host speaks");
    for (int k = 2; k < FW_ANNOUNCE_MS; k++)
        fw_tick(&fw, adc);
    CHECK(fw_telemetry_if_due(&fw, reply, sizeof reply) == 0, "quiet between announcements");
    fw_tick(&fw, adc);
    CHECK(fw_telemetry_if_due(&fw, reply, sizeof reply) > 0, "announced again FW_ANNOUNCE_MS later");

    /* set-point above the limit: clamped to 827 kPa and acknowledged so */
    uint8_t sp[6];
    put_u16(sp, 9999); put_u16(sp + 2, 65535); put_u16(sp + 4, 6894);
    size_t n = send(&fw, MSG_SETPOINT, 1, sp, 6, reply);
    CHECK(n > 0, "ack for a set-point");
    decode(reply, n, raw);
    CHECK(raw[0] == MSG_ACK && raw[4] == ACK_CLAMPED, "ack says clamped (%d)", raw[4]);
    CHECK(get_u16(raw + 5) == FW_MAX_SETPOINT_DKPA && get_u16(raw + 7) == FW_MAX_SETPOINT_DKPA &&
          get_u16(raw + 9) == 6894, "accepted set-points are clamped");
    CHECK(fw.sp[0] == FW_MAX_SETPOINT_DKPA && fw.sp[1] == FW_MAX_SETPOINT_DKPA,
          "set-points in force are clamped");
    /* the streamed set-point: no answer, same clamp */
    uint8_t sp2[6];
    put_u16(sp2, 12000); put_u16(sp2 + 2, 100); put_u16(sp2 + 4, 200);
    CHECK(send(&fw, MSG_SETPOINT_STREAM, 1, sp2, 6, reply) == 0, "stream: no answer");
    CHECK(fw.sp[0] == FW_MAX_SETPOINT_DKPA && fw.sp[1] == 100 && (fw.status & ST_CLAMPED),
          "stream: clamped and flagged");
    send(&fw, MSG_SETPOINT, 1, sp, 6, reply);

    fw_tick(&fw, adc);
    CHECK(fw.fill[0] > 0 && !(fw.status & ST_VENTING), "regulating after a set-point");

    /* heartbeat watchdog: trips exactly FW_HEARTBEAT_TIMEOUT_MS ticks after the last frame */
    int tripped_at = -1;
    for (int t = 2; t < 400; t++) {
        fw_tick(&fw, adc);
        if (tripped_at < 0 && (fw.status & ST_WATCHDOG))
            tripped_at = t;
    }
    CHECK(tripped_at == FW_HEARTBEAT_TIMEOUT_MS, "watchdog after %d ticks", tripped_at);
    CHECK(fw.bleed[0] == 1000 && fw.fill[0] == 0 && fw.bleed[2] == 1000, "watchdog vents");
    n = send(&fw, MSG_SETPOINT, 2, sp, 6, reply);
    decode(reply, n, raw);
    CHECK(raw[4] == ACK_REFUSED && fw.sp[2] == 0, "set-points refused while latched");
    n = send(&fw, MSG_RESET, 3, NULL, 0, reply);
    decode(reply, n, raw);
    CHECK(raw[4] == ACK_OK && !(fw.status & FW_LATCHED), "reset clears the watchdog");

    /* sensor fault: three out-of-band samples vent, two do not */
    put_u16(sp, 3000); put_u16(sp + 2, 0); put_u16(sp + 4, 0);
    send(&fw, MSG_SETPOINT, 4, sp, 6, reply);
    uint16_t bad[5] = {5, 102, 102, 512, 512};
    fw_tick(&fw, bad);
    fw_tick(&fw, bad);
    fw_tick(&fw, adc);
    CHECK(!(fw.status & ST_SENSOR), "two bad samples are not a fault");
    fw_tick(&fw, bad); fw_tick(&fw, bad); fw_tick(&fw, bad);
    CHECK((fw.status & ST_SENSOR) && (fw.fault_mask & 1) && fw.bleed[0] == 1000,
          "sensor fault on R vents");
    send(&fw, MSG_RESET, 5, NULL, 0, reply);

    /* over-pressure: 950 kPa (code 854) on G for three ticks trips and vents */
    send(&fw, MSG_SETPOINT, 6, sp, 6, reply);
    uint16_t high[5] = {102, 854, 102, 512, 512};
    fw_tick(&fw, high); fw_tick(&fw, high);
    CHECK(!(fw.status & ST_OVERPRESSURE), "no trip after two samples");
    fw_tick(&fw, high);
    CHECK((fw.status & ST_OVERPRESSURE) && (fw.fault_mask & (1 << 4)) && fw.bleed[1] == 1000,
          "over-pressure on G vents");
    send(&fw, MSG_RESET, 7, NULL, 0, reply);

    /* E-stop */
    n = send(&fw, MSG_ESTOP, 8, NULL, 0, reply);
    decode(reply, n, raw);
    CHECK(raw[4] == ACK_OK && (fw.status & ST_ESTOP) && fw.bleed[0] == 1000, "E-stop vents");
    send(&fw, MSG_RESET, 9, NULL, 0, reply);

    /* unknown type and bad length are counted, change nothing, and are answered */
    uint16_t before = fw.sp[0];
    n = send(&fw, 0x55, 10, sp, 6, reply);
    decode(reply, n, raw);
    CHECK(raw[4] == ACK_UNKNOWN && fw.rx_msg_errors == 1, "unknown type");
    n = send(&fw, MSG_SETPOINT, 11, sp, 5, reply);
    decode(reply, n, raw);
    CHECK(raw[4] == ACK_BAD_PAYLOAD && fw.rx_msg_errors == 2 && fw.sp[0] == before,
          "short set-point refused");

    /* gains out of range refused */
    uint8_t gp[15] = {0};
    gp[0] = 0xFF;
    put_u32(gp + 1, 0x7FFFFFFF);
    n = send(&fw, MSG_GAINS, 12, gp, 15, reply);
    decode(reply, n, raw);
    CHECK(raw[4] == ACK_BAD_PAYLOAD && fw.gains[0].kp == 102, "kp out of range refused");
    put_u32(gp + 1, FW_KP_MAX + 1);
    n = send(&fw, MSG_GAINS, 13, gp, 15, reply);
    decode(reply, n, raw);
    CHECK(raw[4] == ACK_BAD_PAYLOAD && fw.gains[0].kp == 102, "kp just above FW_KP_MAX refused");
    put_u32(gp + 1, FW_KP_MAX);
    put_u32(gp + 5, FW_KI_MAX + 1);
    n = send(&fw, MSG_GAINS, 14, gp, 15, reply);
    decode(reply, n, raw);
    CHECK(raw[4] == ACK_BAD_PAYLOAD && fw.gains[0].ki == 197, "ki just above FW_KI_MAX refused");
    put_u32(gp + 5, FW_KI_MAX);
    put_u32(gp + 9, FW_KD_MAX);
    n = send(&fw, MSG_GAINS, 15, gp, 15, reply);
    decode(reply, n, raw);
    CHECK(raw[4] == ACK_OK && fw.gains[0].kp == FW_KP_MAX && fw.gains[2].kd == FW_KD_MAX,
          "the largest gains accepted");

    /* telemetry every FW_DEFAULT_TELEMETRY_MS ticks once the host spoke */
    int frames = 0;
    for (int t = 0; t < 50; t++) {
        fw_tick(&fw, adc);
        if (fw_telemetry_if_due(&fw, reply, sizeof reply))
            frames++;
    }
    CHECK(frames == 50 / FW_DEFAULT_TELEMETRY_MS, "telemetry frames: %d", frames);
}

/* A burst of frames that each want an answer: the queue keeps the first
 * FW_REPLY_QUEUE answers in order, drops and counts the rest, and every
 * frame still takes effect. */
static void test_reply_queue(void)
{
    static fw_t fw;
    uint8_t frame[80], reply[80], raw[80];
    fw_init(&fw, 0);
    int burst = FW_REPLY_QUEUE + 5;
    for (int k = 0; k < burst; k++) {
        size_t n = proto_build(0x55, (uint8_t)k, NULL, 0, frame, sizeof frame);
        for (size_t i = 0; i < n; i++)
            fw_rx_byte(&fw, frame[i]);
    }
    CHECK(fw.reply_count == FW_REPLY_QUEUE && fw.tx_dropped == burst - FW_REPLY_QUEUE,
          "queue %d, dropped %d", fw.reply_count, fw.tx_dropped);
    CHECK(fw.rx_msg_errors == burst, "every frame counted (%d)", fw.rx_msg_errors);
    for (int k = 0; k < FW_REPLY_QUEUE; k++) {
        size_t n = fw_next_reply(&fw, reply, sizeof reply);
        CHECK(n > 0 && decode(reply, n, raw) == PROTO_HEADER + LEN_ACK && raw[0] == MSG_ACK && raw[2] == k &&
              raw[4] == ACK_UNKNOWN, "reply %d in order", k);
    }
    CHECK(fw_next_reply(&fw, reply, sizeof reply) == 0, "queue empty");
    /* an E-stop whose answer is dropped still vents */
    for (int k = 0; k < FW_REPLY_QUEUE; k++) {
        size_t n = proto_build(MSG_HELLO, (uint8_t)k, NULL, 0, frame, sizeof frame);
        for (size_t i = 0; i < n; i++)
            fw_rx_byte(&fw, frame[i]);
    }
    size_t n = proto_build(MSG_ESTOP, 99, NULL, 0, frame, sizeof frame);
    for (size_t i = 0; i < n; i++)
        fw_rx_byte(&fw, frame[i]);
    CHECK((fw.status & ST_ESTOP) && fw.bleed[0] == 1000 &&
          fw.tx_dropped == burst - FW_REPLY_QUEUE + 1,
          "E-stop with a full queue");
    /* the count reaches the host */
    n = fw_telemetry(&fw, reply, sizeof reply);
    decode(reply, n, raw);
    CHECK(get_u16(raw + 2 + TEL_TX_DROPPED) == fw.tx_dropped, "tx_dropped in telemetry");
    CHECK(fw_state_size == sizeof(fw_t), "fw_state_size");
}

int main(int argc, char **argv)
{
    test_vectors(argc > 1 ? argv[1] : "test/protocol_vectors.txt");
    test_crc_table();
    test_rx_errors();
    test_pid();
    test_transfer();
    test_safety();
    test_reply_queue();
    printf("%d checks, %d failed\n", checks, failures);
    return failures ? 1 : 0;
}
