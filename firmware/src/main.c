/*
 * softcath firmware for the ATmega2560 (Arduino Mega 2560) at 16 MHz.
 *
 * Pins: the table in pins.h (valves on Timer4 and Timer3 compare outputs,
 * transducers and thumb-stick on ADC0..ADC4); host link on USART0 (the
 * Mega's USB serial), FW_BAUD 8N1 (500 000 baud; 115 200 when built with
 * `make BAUD=115200`).
 * Valve PWM: fast PWM, TOP = ICR = 7999 -> 2 kHz, into the current driver of
 * each proportional valve.
 *
 * Timing: Timer0 interrupts at 1 kHz and starts a sweep of the three
 * transducer channels and one stick axis (interrupt-driven, ~0.5 ms at a
 * 125 kHz ADC clock); when the sweep
 * completes, the main loop runs one control tick (fw_tick), writes the six
 * duties, queues telemetry, and sleeps. The AVR watchdog (60 ms) is fed once
 * per tick, so a hung loop resets the chip, and every valve pin then returns
 * to an input (no drive: both valves of a normally-closed pair shut).
 */
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>

#include "fw_core.h"
#include "pins.h"

#define PWM_TOP 7999u
#define N_ADC 5

static fw_t fw;

/* ADC multiplexer channel of each sample, from the pin table */
#define ADC_MUX_OF(signal, index, channel, arduino) [index] = channel,
static const uint8_t adc_mux[N_ADC] = { SOFTCATH_ANALOG(ADC_MUX_OF) };

static volatile uint16_t adc_value[N_ADC];
static volatile uint8_t adc_channel;
static volatile uint8_t sweep_done;

/* Ring buffers between the USART interrupts and the main loop (power-of-two
 * sizes, single producer and single consumer each). */
#define RX_SIZE 128
#define RX_PER_TICK 64 /* more than the line brings in 1 ms */
/* Host frames are handled after the tick until 0.7 ms (Timer0 counts of 4 us)
 * after it began, which leaves the rest of the period to the interrupts and
 * the next sweep. Bytes beyond wait for the next tick; a flood that outruns
 * that fills the ring, and the bytes the ring drops show up as damaged
 * frames (counted in the telemetry). */
#define RX_DEADLINE_COUNTS 175
#define TX_SIZE 256
static volatile uint8_t rx_buf[RX_SIZE];
static volatile uint8_t rx_head, rx_tail;
static volatile uint8_t tx_buf[TX_SIZE];
static volatile uint8_t tx_head, tx_tail;
/* Room a reply must leave in the transmit ring, so that the telemetry (what
 * the host checks an E-stop against) never waits behind a burst of replies. */
#define TX_TELEMETRY_ROOM (PROTO_MAX_ENCODED + 1)

uint8_t mcusr_at_boot __attribute__((section(".noinit")));

/* Read and clear the reset cause before anything else, and stop a watchdog
 * left running by a watchdog reset (it stays enabled across the reset). */
void early_init(void) __attribute__((naked, used, section(".init3")));
void early_init(void)
{
    mcusr_at_boot = MCUSR;
    MCUSR = 0;
    wdt_disable();
}

ISR(TIMER0_COMPA_vect)
{
    adc_channel = 0;
    ADMUX = (1 << REFS0) | adc_mux[0];
    ADCSRA |= (1 << ADSC);
}

/* Each tick converts the three transducers and one thumb-stick axis, x and
 * y in turn: the control loop needs every pressure every millisecond, a
 * hand on a stick no more than 500 samples a second, and each conversion
 * costs an interrupt. */
static volatile uint8_t stick_axis;

ISR(ADC_vect)
{
    uint8_t ch = adc_channel;
    adc_value[ch] = ADC;
    if (ch < 2) {
        ch++;
    } else if (ch == 2) {
        ch = (uint8_t)(3 + stick_axis);
        stick_axis ^= 1;
    } else {
        sweep_done = 1;
        return;
    }
    adc_channel = ch;
    ADMUX = (1 << REFS0) | adc_mux[ch];
    ADCSRA |= (1 << ADSC);
}

ISR(USART0_RX_vect)
{
    uint8_t b = UDR0;
    uint8_t next = (uint8_t)((rx_head + 1) & (RX_SIZE - 1));
    if (next != rx_tail) { /* else dropped: the framing layer will see a bad frame */
        rx_buf[rx_head] = b;
        rx_head = next;
    }
}

ISR(USART0_UDRE_vect)
{
    if (tx_head == tx_tail) {
        UCSR0B &= (uint8_t)~(1 << UDRIE0);
        return;
    }
    UDR0 = tx_buf[tx_tail];
    tx_tail = (uint8_t)(tx_tail + 1); /* TX_SIZE is 256: wraps by itself */
}

static uint8_t tx_free(void)
{
    return (uint8_t)(tx_tail - tx_head - 1);
}

static void tx_write(const uint8_t *data, size_t len)
{
    if (len > tx_free()) {
        fw.tx_dropped++; /* never block the control loop on a slow host */
        return;
    }
    /* only this function moves tx_head: keep it in a register for the copy */
    uint8_t head = tx_head;
    for (size_t i = 0; i < len; i++)
        tx_buf[head++] = data[i];
    tx_head = head;
    UCSR0B |= (1 << UDRIE0);
}

static inline uint16_t duty_to_ocr(uint16_t permille)
{
    uint16_t v = (uint16_t)(permille << 3); /* permille <= 1000, so no overflow */
    return v > PWM_TOP ? PWM_TOP : v;
}

#define FILL_DUTY(muscle) fw.fill[muscle]
#define BLEED_DUTY(muscle) fw.bleed[muscle]
#define VALVE_WRITE(signal, muscle, kind, t, ch, port, bit, arduino, rest) \
    OCR##t##ch = duty_to_ocr(kind##_DUTY(muscle));

static void write_valves(void)
{
    SOFTCATH_VALVES(VALVE_WRITE)
}

static void hw_init(void)
{
    /* OC3B/OC3C share PE4/PE5 with INT4/INT5. Those interrupts stay masked
     * (EIMSK = 0); selecting edge sense instead of the reset default (low
     * level), before the pins become outputs, changes nothing on the chip, but keeps simavr from polling the
     * two PWM pins every cycle while they are low (it made the simulation
     * ~40x slower). */
    EICRB = (1 << ISC40) | (1 << ISC50);

    /* Valve timers (pins.h): fast PWM mode 14 (TOP = ICR), clk/1. Mode bits
     * first, then TOP, then the compare units and their pins, vented. */
#define VALVE_TIMER_INIT(t) \
    TCCR##t##A = (1 << WGM##t##1); \
    TCCR##t##B = (1 << WGM##t##3) | (1 << WGM##t##2) | (1 << CS##t##0); \
    ICR##t = PWM_TOP;
    SOFTCATH_VALVE_TIMERS(VALVE_TIMER_INIT)
#define VALVE_PIN_INIT(signal, muscle, kind, t, ch, port, bit, arduino, rest) \
    OCR##t##ch = duty_to_ocr(kind##_DUTY(muscle)); \
    TCCR##t##A |= (1 << COM##t##ch##1); /* non-inverting */ \
    DDR##port |= (1 << bit);
    SOFTCATH_VALVES(VALVE_PIN_INIT)

    /* Timer0: CTC at 1 kHz (16 MHz / 64 / 250) */
    TCCR0A = (1 << WGM01);
    TCCR0B = (1 << CS01) | (1 << CS00);
    OCR0A = 249;
    TIMSK0 = (1 << OCIE0A);

    /* ADC: AVcc reference, clk/128 = 125 kHz, interrupt per conversion;
     * digital input buffers off on the analog pins */
    DIDR0 = 0x1F;
    ADMUX = (1 << REFS0);
    ADCSRB = 0;
    ADCSRA = (1 << ADEN) | (1 << ADIE) | (1 << ADPS2) | (1 << ADPS1) | (1 << ADPS0);

    /* USART0: FW_BAUD with U2X, 8N1 (500 000 baud: 16 MHz / 8 / (3 + 1), exact) */
    UCSR0A = (1 << U2X0);
    UBRR0 = FW_UBRR;
    UCSR0C = (1 << UCSZ01) | (1 << UCSZ00);
    UCSR0B = (1 << RXEN0) | (1 << TXEN0) | (1 << RXCIE0);
}

/* Timer0 counts (4 us each) since `t0`; TCNT0 wraps at 250 in CTC mode. */
static inline uint8_t timer0_since(uint8_t t0)
{
    uint8_t t1 = TCNT0;
    return (uint8_t)(t1 >= t0 ? (unsigned)(t1 - t0) : t1 + 250u - t0);
}

int main(void)
{
    static uint8_t out[PROTO_MAX_ENCODED + 2];

    fw_init(&fw, (mcusr_at_boot & (1 << WDRF)) != 0);
    hw_init();
    write_valves();
    wdt_enable(WDTO_60MS);
    set_sleep_mode(SLEEP_MODE_IDLE);
    sei();

    for (;;) {
        if (sweep_done) {
            /* The control tick first, as soon as the samples are in, so that
             * nothing the host sends can delay it. */
            uint16_t adc[N_ADC];
            uint8_t t0 = TCNT0;
            cli();
            sweep_done = 0;
            for (uint8_t i = 0; i < N_ADC; i++)
                adc[i] = adc_value[i];
            sei();
            fw_tick(&fw, adc);
            write_valves();
            wdt_reset();
            size_t n = fw_telemetry_if_due(&fw, out, sizeof out);
            if (n)
                tx_write(out, n);
            /* the reply budget: see FW_REPLIES_PER_TICK */
            for (uint8_t k = 0; k < FW_REPLIES_PER_TICK && fw.reply_count &&
                                tx_free() >= TX_TELEMETRY_ROOM + PROTO_MAX_ENCODED + 1; k++) {
                n = fw_next_reply(&fw, out, sizeof out);
                if (n)
                    tx_write(out, n);
            }

            /* Then host bytes, until RX_DEADLINE_COUNTS after the tick began
             * (and at most RX_PER_TICK of them): what arrived is used by the
             * next tick; waking for every byte cost more than the bytes
             * themselves. The ISR only moves rx_head; read it once, and keep
             * our tail in a register until the batch is done. */
            uint8_t head = rx_head, tail = rx_tail;
            for (uint8_t budget = RX_PER_TICK; budget && tail != head; budget--) {
                uint8_t b = rx_buf[tail];
                tail = (uint8_t)((tail + 1) & (RX_SIZE - 1));
                rx_tail = tail;
                /* a completed frame is the costly part (decode, CRC, handling;
                 * its answer joins the reply queue): check the time after each */
                if (fw_rx_byte(&fw, b) && timer0_since(t0) >= RX_DEADLINE_COUNTS)
                    budget = 1;
#ifdef FW_TEST_HOOKS
                /* test build only: frame type 0x7E hangs the loop so that
                 * the tests can watch the AVR watchdog reset the chip */
                if (fw.rx.frame_len >= 2 && fw.rx.frame[0] == 0x7E) {
                    fw.rx.frame_len = 0;
                    for (;;) {
                    }
                }
#endif
            }

            /* work of this tick as a share of the 250-count Timer0 period;
             * a sweep that completed while we worked means the tick overran
             * its whole period */
            uint8_t dt = timer0_since(t0);
            /* dt * 100 / 250 without a division: 103 / 256 = 0.402 */
            uint8_t pct = (uint8_t)(((uint16_t)dt * 103u) >> 8);
            if (sweep_done)
                pct = 100;
            fw_set_load(&fw, pct);
        }

        cli();
        if (!sweep_done) {
            sleep_enable();
            sei();
            sleep_cpu();
            sleep_disable();
        } else {
            sei();
        }
    }
}
