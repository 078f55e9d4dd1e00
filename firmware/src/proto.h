/*
 * softcath wire protocol: one definition for the firmware side.
 *
 * The Python side (src/softcath/hardware/protocol.py) mirrors every constant
 * and layout below; tests/test_hardware_protocol.py reads this header and
 * checks that the two agree, and both sides are checked against the shared
 * vectors in firmware/test/protocol_vectors.txt.
 *
 * Frame on the wire:   COBS( type | seq | payload... | crc_lo | crc_hi ) 0x00
 *   - COBS (Cheshire & Baker, 1999) removes every 0x00 from the frame, so a
 *     0x00 always ends a frame and a receiver resynchronises after garbage.
 *   - CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, xorout 0;
 *     check value 0x29B1 for "123456789") over type, seq and payload.
 *   - seq: a per-sender 8-bit counter; the device echoes the host's seq in
 *     every ACK so the host can match replies to requests.
 *   - all multi-byte fields little-endian.
 * Pressures are gauge, in units of 0.1 kPa ("dkPa"); duties in permille.
 */
#ifndef SOFTCATH_PROTO_H
#define SOFTCATH_PROTO_H

#include <stdint.h>
#include <stddef.h>

#define PROTO_VERSION 2

/* Largest decoded frame (type + seq + payload + crc) either side accepts. */
#define PROTO_MAX_FRAME 64
/* Largest encoded frame without its delimiter: COBS adds one byte per 254. */
#define PROTO_MAX_ENCODED (PROTO_MAX_FRAME + 2)
#define PROTO_HEADER 2
#define PROTO_CRC 2
#define PROTO_MAX_PAYLOAD (PROTO_MAX_FRAME - PROTO_HEADER - PROTO_CRC)

/* Host -> device message types. */
#define MSG_SETPOINT   0x01 /* u16 sp_dkpa[3]                                  */
#define MSG_GAINS      0x02 /* u8 muscle (0..2, 0xFF all), i32 kp, ki, kd,
                               u16 deadband_permille                          */
#define MSG_HEARTBEAT  0x03 /* empty                                           */
#define MSG_ESTOP      0x04 /* empty                                           */
#define MSG_RESET      0x05 /* empty: clear latched faults, set-points to 0    */
#define MSG_CONFIG     0x06 /* u8 telemetry_period_ms (0: off) [, u16 trip_dkpa:
                               a lower over-pressure trip, until RESET]       */
#define MSG_HELLO      0x07 /* empty: device answers with MSG_INFO             */
#define MSG_SETPOINT_STREAM 0x08 /* u16 sp_dkpa[3], not acknowledged: for a host
                               streaming set-points at its loop rate; the
                               telemetry shows what is in force (ST_CLAMPED)  */

/* Device -> host message types. */
#define MSG_TELEMETRY  0x81
#define MSG_ACK        0x82 /* u8 host_seq, u8 acked_type, u8 result, then for
                               MSG_SETPOINT the accepted u16 sp_dkpa[3]        */
#define MSG_INFO       0x83
#define MSG_BOOT       0x84 /* INFO's payload, unasked: the firmware has just booted
                               (every 100 ms until a host speaks)             */

/* Payload lengths. */
#define LEN_SETPOINT   6
#define LEN_GAINS      15
#define LEN_CONFIG     1
#define LEN_CONFIG_TRIP 3 /* u8 telemetry_period_ms, u16 trip_dkpa (lower only) */
#define LEN_ACK        3
#define LEN_ACK_SETPOINT 9
#define LEN_INFO       14
#define LEN_TELEMETRY  51

/* ACK result codes. */
#define ACK_OK         0
#define ACK_CLAMPED    1 /* accepted, but a set-point was above the limit     */
#define ACK_REFUSED    2 /* a latched fault or E-stop is active               */
#define ACK_BAD_PAYLOAD 3 /* wrong length or an out-of-range field            */
#define ACK_UNKNOWN    4 /* unknown message type                              */

/* Status flags (telemetry u16 status). */
#define ST_HOST_SEEN    (1u << 0) /* a valid frame arrived since boot          */
#define ST_ESTOP        (1u << 1) /* E-stop latched                            */
#define ST_WATCHDOG     (1u << 2) /* heartbeat lost: no valid frame in time    */
#define ST_OVERPRESSURE (1u << 3) /* a muscle exceeded the trip pressure       */
#define ST_SENSOR       (1u << 4) /* a transducer voltage left its valid band  */
#define ST_VENTING      (1u << 5) /* every fill valve shut, every bleed open   */
#define ST_CLAMPED      (1u << 6) /* the last set-point frame was clamped      */
#define ST_WDT_RESET    (1u << 7) /* last boot was caused by the AVR watchdog  */
#define ST_OVERRUN      (1u << 8) /* a control tick overran its period         */

/*
 * Telemetry payload (LEN_TELEMETRY bytes): the offsets below are the one
 * definition of its layout (fw_telemetry writes through them; protocol.py's
 * TELEMETRY_FIELDS must give the same offsets, and a test checks that).
 */
#define TEL_TICK_MS        0  /* u32 ms since boot                                   */
#define TEL_P_DKPA         4  /* i16[3] measured pressures                           */
#define TEL_SP_DKPA       10  /* u16[3] set-points in force                          */
#define TEL_FILL          16  /* u16[3] fill duties, permille                        */
#define TEL_BLEED         22  /* u16[3] bleed duties, permille                       */
#define TEL_STATUS        28  /* u16 ST_* flags                                      */
#define TEL_FAULT_MASK    30  /* u8 bits 0-2 sensor fault R,G,B; 3-5 over-pressure   */
#define TEL_RX_OK         31  /* u16 valid frames received                           */
#define TEL_RX_CRC        33  /* u16 frames with a bad CRC                           */
#define TEL_RX_FRAME      35  /* u16 bad COBS, too short, oversized                  */
#define TEL_RX_MSG        37  /* u16 unknown type, bad length or field               */
#define TEL_LAST_SEQ      39  /* u8 the host's last seq                              */
#define TEL_STICK         40  /* u16[2] raw ADC codes of the thumb-stick axes        */
#define TEL_SINCE_HOST    44  /* u16 ms since the last valid frame (saturates)       */
#define TEL_LOAD          46  /* u8 share of the last tick's period spent working    */
#define TEL_LOAD_MAX      47  /* u8 largest since the last RESET                     */
#define TEL_ADC_FAULTS    48  /* u8 consecutive out-of-band samples (worst muscle)   */
#define TEL_TX_DROPPED    49  /* u16 replies and frames not sent: the reply queue was
                                 full, or the transmit buffer had no room            */

/*
 * INFO payload (LEN_INFO bytes), the same way (protocol.py's INFO_FIELDS).
 */
#define INFO_PROTO_VERSION  0  /* u8                      */
#define INFO_FW_VERSION     1  /* u16                     */
#define INFO_MAX_SETPOINT   3  /* u16 dkPa                */
#define INFO_OVERPRESSURE   5  /* u16 dkPa, the trip in force */
#define INFO_HEARTBEAT_MS   7  /* u16 heartbeat timeout   */
#define INFO_TICK_HZ        9  /* u16                     */
#define INFO_TELEMETRY_MS  11  /* u8 telemetry period     */
#define INFO_BAUD_DIV100   12  /* u16                     */

uint16_t proto_crc16(const uint8_t *data, size_t len);
uint16_t proto_crc16_update(uint16_t crc, uint8_t byte);
/* proto_crc_table[i] = proto_crc16_update(0, i); in flash (PROGMEM) on the AVR,
 * so read it there with pgm_read_word. */
extern const uint16_t proto_crc_table[256];

/* COBS. Return the output length, or -1 when the output would not fit in
 * `cap` bytes (encode, decode) or the input is not valid COBS (decode).
 * Neither side includes the 0x00 delimiter. */
int proto_cobs_encode(const uint8_t *in, size_t len, uint8_t *out, size_t cap);
int proto_cobs_decode(const uint8_t *in, size_t len, uint8_t *out, size_t cap);

/* Build a whole wire frame (encoded, with the trailing 0x00) into `out`.
 * Returns its length or 0 when it does not fit. */
size_t proto_build(uint8_t type, uint8_t seq, const uint8_t *payload, size_t len,
                   uint8_t *out, size_t cap);

/* Streaming receiver: feed bytes one at a time. */
typedef struct {
    uint8_t buf[PROTO_MAX_ENCODED];
    uint8_t len;
    uint8_t overflow;          /* discarding until the next 0x00 */
    uint16_t ok, crc_errors, frame_errors;
    /* The last good frame (valid until the next call that returns 1). */
    uint8_t frame[PROTO_MAX_FRAME];
    uint8_t frame_len;         /* decoded length without the CRC */
} proto_rx_t;

void proto_rx_init(proto_rx_t *rx);
/* Returns 1 when `byte` completed a valid frame (in rx->frame), else 0. */
int proto_rx_feed(proto_rx_t *rx, uint8_t byte);

static inline void put_u16(uint8_t *p, uint16_t v) { p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); }
static inline void put_u32(uint8_t *p, uint32_t v) {
    p[0] = (uint8_t)v; p[1] = (uint8_t)(v >> 8); p[2] = (uint8_t)(v >> 16); p[3] = (uint8_t)(v >> 24);
}
static inline uint16_t get_u16(const uint8_t *p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }
static inline uint32_t get_u32(const uint8_t *p) {
    return (uint32_t)p[0] | ((uint32_t)p[1] << 8) | ((uint32_t)p[2] << 16) | ((uint32_t)p[3] << 24);
}

#endif
