/*
 * softcath-harness: run the real firmware ELF in simavr and couple it to a
 * plant model that lives in another process (softcath.hardware.simavr).
 *
 *   softcath-harness --ctl-fd N [--elf FILE] [--boot HEX] [--flash-in BIN]
 *                    [--flash-out BIN] [--auto-reset] [--paced SPEED]
 *                    [--period-us US] [--profile FILE] [-v]
 *
 * - --elf loads the application into flash (from address 0), as a programmer
 *   would; --flash-in loads a whole raw flash image instead (what an earlier
 *   run saved with --flash-out at its exit).
 * - --boot HEX puts a bootloader (Intel hex, e.g. the Arduino Mega's stock
 *   stk500v2) at its address and starts the core there at every reset, as a
 *   Mega's BOOTRST fuse does; that bootloader then programs the flash through
 *   USART0 with SPM, exactly as on the board.
 * - --auto-reset resets the chip whenever a program opens the pty (the line
 *   discipline reports the flush that opening does), as a Mega's DTR line
 *   does through its 100 nF capacitor; CMD flags reset it on cue (external
 *   reset, brown-out) in lockstep runs.
 * - Valve pins follow the pin table (firmware/src/pins.h): a pin that is no
 *   output leaves the driver's input to its pull resistor (fill shut, bleed
 *   open); a plain output drives its level; a compare output its duty.
 *
 * - USART0 is exposed as a pseudo-terminal; its name is the first thing sent
 *   on the control channel, and the host opens it with pyserial exactly as it
 *   would open a board's USB serial port.
 * - Every period (1 ms of simulated time by default) the harness stops the
 *   core, sends a STATE record on the control fd (the six valve duties read
 *   from the PWM registers, awake cycles, UART byte counts) and blocks for a
 *   CMD record (the five analog inputs in millivolts). The plant integrates
 *   in between: lockstep in simulated time, so runs are deterministic. The
 *   first CMD comes before any STATE and sets the inputs at power-up.
 * - Lockstep also covers the serial link: a CMD carries how many bytes the
 *   host has written to the pty so far, and the harness waits until it has
 *   read them all before simulating on. With --paced SPEED the harness
 *   additionally keeps simulated time at SPEED x the wall clock (live use).
 *
 * --profile FILE writes, at exit, the awake cycles spent at each program
 * address ("word-address cycles" per line) for `softcath hil profile`-style
 * analysis with avr-nm.
 *
 * Records are little-endian, fixed size (see struct state_rec, cmd_rec); the
 * Python side defines the same layouts.
 */
#define _DEFAULT_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pty.h>
#include <signal.h>
#include <sys/ioctl.h>
#include <sys/prctl.h>
#include <stdarg.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_core.h>
#include <sim_irq.h>
#include <sim_io.h>
#include <sim_cycle_timers.h>
#include <sim_time.h>
#include <avr_uart.h>
#include <avr_adc.h>
#include <sim_hex.h>

#include "pins.h"

#define HELLO_MAGIC 0x31484353u /* "SCH1" */
#define STATE_MAGIC 0x54415453u /* "STAT" */
#define CMD_MAGIC   0x444E4D43u /* "CMND" */
#define CMD_QUIT    0x0001u
#define CMD_RESET_EXTERNAL 0x0002u /* pulse RESET (what DTR does through its capacitor) */
#define CMD_RESET_BROWNOUT 0x0004u /* supply dipped below the BOD level and came back */
#define NO_WAIT     0xFFFFFFFFu

#pragma pack(push, 1)
struct hello_rec {
    uint32_t magic;
    uint32_t frequency;
    uint32_t period_us;
    char pty[64];
};
struct state_rec {
    uint32_t magic;
    uint32_t period;          /* periods simulated so far */
    uint64_t cycle;           /* simulated CPU cycles */
    uint16_t duty[6];         /* fill R, G, B, bleed R, G, B; 0..65535 = 0..100 % */
    uint32_t awake_cycles;    /* cycles the core was not asleep in this period */
    uint32_t uart_tx_total;   /* bytes the AVR has sent */
    uint32_t uart_rx_total;   /* bytes delivered into the AVR's USART */
    uint8_t mcu_state;        /* simavr cpu_* state */
    uint8_t resets;           /* resets seen (e.g. by the AVR watchdog) */
    uint16_t dropped;         /* bytes dropped between the pty and the USART */
    uint32_t uart_baud;       /* USART0 rate the chip has set (UBRR0, U2X0), baud */
    uint32_t pc;              /* program counter (bytes) at the end of the period */
};
struct cmd_rec {
    uint32_t magic;
    uint16_t millivolts[5];   /* ADC0..ADC4 */
    uint16_t flags;
    uint32_t host_tx_total;   /* bytes the host has written to the pty; NO_WAIT: none */
};
#pragma pack(pop)

static avr_t *avr;
static int ctl_fd = -1, pty_master = -1, pty_slave = -1;
static int verbose;

/* pty -> USART */
#define QSIZE 8192
static uint8_t rxq[QSIZE];
static size_t rxq_head, rxq_tail;
static int uart_xon = 1;
static uint32_t pty_read_total, uart_rx_total;
static uint16_t dropped;

/* USART -> pty */
static uint8_t txq[QSIZE];
static size_t txq_len;
static uint32_t uart_tx_total;

static avr_irq_t *uart_in_irq;
static avr_irq_t *adc_irq[5];
static volatile int period_due;
static uint32_t period_cycles;
static uint8_t resets;

static void die(const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    fprintf(stderr, "softcath-harness: ");
    vfprintf(stderr, fmt, ap);
    fprintf(stderr, "\n");
    va_end(ap);
    exit(1);
}

static void quiet_logger(avr_t *a, const int level, const char *fmt, va_list ap)
{
    (void)a;
    /* simavr's own messages go to stderr, never near the control channel */
    if (verbose || level <= LOG_ERROR) {
        vfprintf(stderr, fmt, ap);
    }
}

/* In lockstep, bytes the host wrote after its last command must wait for
 * the next period (they may already sit in the pty): deliver only up to the
 * count that command announced. */
static uint32_t deliver_limit = NO_WAIT;

static void pump_uart(void)
{
    while (uart_xon && rxq_tail != rxq_head &&
           (deliver_limit == NO_WAIT || (int32_t)(deliver_limit - uart_rx_total) > 0)) {
        uint8_t b = rxq[rxq_tail];
        rxq_tail = (rxq_tail + 1) % QSIZE;
        uart_rx_total++;
        avr_raise_irq(uart_in_irq, b); /* may drop XON synchronously */
    }
}

static void uart_out_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq; (void)param;
    uart_tx_total++;
    if (txq_len < QSIZE)
        txq[txq_len++] = (uint8_t)value;
    else
        dropped++;
}

static void uart_xon_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq; (void)value; (void)param;
    uart_xon = 1;
    pump_uart();
}

static void uart_xoff_hook(struct avr_irq_t *irq, uint32_t value, void *param)
{
    (void)irq; (void)value; (void)param;
    uart_xon = 0;
}

static avr_cycle_count_t period_timer(struct avr_t *a, avr_cycle_count_t when, void *param)
{
    (void)a; (void)param;
    period_due = 1;
    return when + period_cycles;
}

/* simavr's own sleep callback paces a sleeping core to the wall clock
 * (usleep); this harness does its own pacing, so a sleeping core only skips
 * ahead (simavr's core loop then adds how_long + 1 cycles). Counting those
 * cycles here is what measures the CPU load: every other cycle the core was
 * awake. */
static uint64_t asleep_cycles;

static void no_wall_sleep(avr_t *a, avr_cycle_count_t how_long)
{
    (void)a;
    asleep_cycles += how_long + 1;
}

/* Is our period timer in simavr's list? (avr_cycle_timer_status cannot tell:
 * it also returns 0 for a timer that is due but not yet run.) */
static int period_timer_armed(void)
{
    for (avr_cycle_timer_slot_p t = avr->cycle_timers.timer; t; t = t->next)
        if (t->timer == period_timer)
            return 1;
    return 0;
}

/* Returns 0 when the controller has gone away (its end of the channel closed). */
static int write_all(int fd, const void *buf, size_t len)
{
    const uint8_t *p = buf;
    while (len) {
        ssize_t n = write(fd, p, len);
        if (n < 0) {
            if (errno == EINTR)
                continue;
            if (errno == EPIPE || errno == ECONNRESET)
                return 0;
            die("control channel write failed: %s", strerror(errno));
        }
        p += n;
        len -= (size_t)n;
    }
    return 1;
}

static int read_all(int fd, void *buf, size_t len)
{
    uint8_t *p = buf;
    while (len) {
        ssize_t n = read(fd, p, len);
        if (n == 0)
            return 0; /* controller went away */
        if (n < 0) {
            if (errno == EINTR)
                continue;
            if (errno == ECONNRESET)
                return 0;
            die("control channel read failed: %s", strerror(errno));
        }
        p += n;
        len -= (size_t)n;
    }
    return 1;
}

/* The pty master is in packet mode: every read starts with a status byte,
 * 0 before data, else flags alone. TIOCPKT_FLUSHREAD comes when the program
 * on the other side flushes its input, which pyserial and avrdude do when
 * they open the port: with --auto-reset that is the DTR pulse of a Mega. */
static int auto_reset, reset_requested;

static void pty_read_available(int timeout_ms)
{
    struct pollfd pfd = { .fd = pty_master, .events = POLLIN };
    if (poll(&pfd, 1, timeout_ms) <= 0 || !(pfd.revents & POLLIN))
        return;
    for (;;) {
        size_t space = (rxq_tail + QSIZE - rxq_head - 1) % QSIZE;
        if (space == 0)
            break;
        uint8_t tmp[513];
        size_t want = (space < sizeof tmp - 1 ? space : sizeof tmp - 1) + 1;
        ssize_t n = read(pty_master, tmp, want);
        if (n <= 0)
            break; /* EAGAIN, or EIO while no one has the slave open */
        if (tmp[0] != TIOCPKT_DATA) {
            if ((tmp[0] & TIOCPKT_FLUSHREAD) && auto_reset)
                reset_requested = 1;
            continue;
        }
        for (ssize_t i = 1; i < n; i++) {
            rxq[rxq_head] = tmp[i];
            rxq_head = (rxq_head + 1) % QSIZE;
        }
        pty_read_total += (uint32_t)(n - 1);
    }
}

static void pty_flush_out(void)
{
    size_t off = 0;
    while (off < txq_len) {
        ssize_t n = write(pty_master, txq + off, txq_len - off);
        if (n <= 0)
            break; /* host not reading: keep the rest for the next period */
        off += (size_t)n;
    }
    memmove(txq, txq + off, txq_len - off);
    txq_len -= off;
}

static uint16_t read16(uint16_t addr)
{
    return (uint16_t)(avr->data[addr] | (avr->data[addr + 1] << 8));
}

/* ATmega2560 data-space addresses (datasheet, register summary) */
#define TIMER_BASE_1 0x80
#define TIMER_BASE_3 0x90
#define TIMER_BASE_4 0xA0
#define TIMER_BASE_5 0x120
#define CH_OCR_A 0x8 /* OCRnA, B, C from TCCRnA; ICRn at +6 */
#define CH_OCR_B 0xA
#define CH_OCR_C 0xC
#define CH_COM_A 6   /* COMnx1:0 in TCCRnA */
#define CH_COM_B 4
#define CH_COM_C 2
#define PORT_DDR_B 0x24 /* PORTx at DDRx + 1 */
#define PORT_DDR_E 0x2D
#define PORT_DDR_H 0x101
#define PORT_DDR_L 0x10A
#define REST_PULL_DOWN 0u
#define REST_PULL_UP 65535u
#define SLOT_FILL 0
#define SLOT_BLEED 3
#define MCUSR_ADDR 0x54
#define UCSR0A_ADDR 0xC0
#define UBRR0_ADDR 0xC4

struct valve_pin {
    uint16_t tccra, ocr, icr, ddr;
    uint8_t com_shift, bit;
    uint16_t rest;
    int slot;
};
#define HARNESS_VALVE(signal, muscle, kind, t, ch, port, bit_, arduino, rest_) \
    { TIMER_BASE_##t, TIMER_BASE_##t + CH_OCR_##ch, TIMER_BASE_##t + 6, PORT_DDR_##port, \
      CH_COM_##ch, bit_, REST_##rest_, SLOT_##kind + muscle },
static const struct valve_pin valve_pins[6] = { SOFTCATH_VALVES(HARNESS_VALVE) };

/* What the valve driver sees on one pin: its pull resistor while the pin is
 * no output (reset, bootloader), the level of a plain output, or the duty of
 * the compare unit (non-inverting or inverting fast PWM: OCR / TOP). */
static uint16_t pin_duty(const struct valve_pin *v)
{
    uint8_t mask = (uint8_t)(1u << v->bit);
    if (!(avr->data[v->ddr] & mask))
        return v->rest;
    uint8_t com = (avr->data[v->tccra] >> v->com_shift) & 0x3;
    if (com == 0 || com == 1) /* disconnected from the timer: the PORT bit */
        return (avr->data[v->ddr + 1] & mask) ? 65535 : 0;
    uint16_t top = read16(v->icr), ocr = read16(v->ocr);
    uint16_t d = top == 0 ? 0 : ocr >= top ? 65535 : (uint16_t)(((uint32_t)ocr * 65535u) / top);
    return com == 2 ? d : (uint16_t)(65535u - d);
}

static void valve_duties(uint16_t duty[6])
{
    for (int i = 0; i < 6; i++)
        duty[valve_pins[i].slot] = pin_duty(&valve_pins[i]);
}

static uint32_t uart_baud(void)
{
    uint32_t div = (avr->data[UCSR0A_ADDR] & 0x02) ? 8u : 16u;
    uint32_t ubrr = read16(UBRR0_ADDR) & 0x0FFF;
    return (avr->frequency + div * (ubrr + 1) / 2) / (div * (ubrr + 1));
}

static avr_cycle_count_t period_timer(struct avr_t *a, avr_cycle_count_t when, void *param);

/* A reset drops every cycle timer: re-arm ours on the next period boundary. */
static void rearm_period_timer(void)
{
    avr_cycle_count_t next = (avr->cycle / period_cycles + 1) * period_cycles;
    avr_cycle_timer_register(avr, next - avr->cycle, period_timer, NULL);
}

/* An external or brown-out reset: every register to its reset value, the
 * cause in MCUSR (EXTRF bit 1, BORF bit 2), the core at the reset vector. */
static void chip_reset(uint8_t mcusr_bits)
{
    avr_reset(avr);
    avr->data[MCUSR_ADDR] |= mcusr_bits;
    resets++;
    rearm_period_timer();
}

/* Put an Intel hex image (a bootloader) into flash; returns its lowest address. */
static uint32_t load_hex(const char *path)
{
    ihex_chunk_p chunks = NULL;
    int n = read_ihex_chunks(path, &chunks);
    if (n <= 0)
        die("cannot read Intel hex %s", path);
    uint32_t lowest = UINT32_MAX;
    for (int i = 0; i < n; i++) {
        if (chunks[i].baseaddr + chunks[i].size > avr->flashend + 1)
            die("%s does not fit the flash (chunk at 0x%x)", path, chunks[i].baseaddr);
        memcpy(avr->flash + chunks[i].baseaddr, chunks[i].data, chunks[i].size);
        if (chunks[i].baseaddr < lowest)
            lowest = chunks[i].baseaddr;
    }
    free_ihex_chunks(chunks);
    return lowest;
}

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + ts.tv_nsec * 1e-9;
}

int main(int argc, char **argv)
{
    const char *elf = NULL, *profile = NULL, *boot = NULL, *flash_in = NULL, *flash_out = NULL;
    double paced = 0.0;
    uint32_t period_us = 1000;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--elf") && i + 1 < argc)
            elf = argv[++i];
        else if (!strcmp(argv[i], "--ctl-fd") && i + 1 < argc)
            ctl_fd = atoi(argv[++i]);
        else if (!strcmp(argv[i], "--paced") && i + 1 < argc)
            paced = atof(argv[++i]);
        else if (!strcmp(argv[i], "--period-us") && i + 1 < argc)
            period_us = (uint32_t)atoi(argv[++i]);
        else if (!strcmp(argv[i], "--profile") && i + 1 < argc)
            profile = argv[++i];
        else if (!strcmp(argv[i], "--boot") && i + 1 < argc)
            boot = argv[++i];
        else if (!strcmp(argv[i], "--flash-in") && i + 1 < argc)
            flash_in = argv[++i];
        else if (!strcmp(argv[i], "--flash-out") && i + 1 < argc)
            flash_out = argv[++i];
        else if (!strcmp(argv[i], "--auto-reset"))
            auto_reset = 1;
        else if (!strcmp(argv[i], "-v"))
            verbose = 1;
        else
            die("usage: softcath-harness --ctl-fd N [--elf FILE] [--boot HEX] [--flash-in BIN] "
                "[--flash-out BIN] [--auto-reset] [--paced SPEED] [--period-us US] "
                "[--profile FILE] [-v]");
    }
    if ((!elf && !boot && !flash_in) || ctl_fd < 0)
        die("--ctl-fd and one of --elf, --boot, --flash-in are required");
    signal(SIGPIPE, SIG_IGN);
    /* never outlive the controller, even with the core stuck between periods */
    prctl(PR_SET_PDEATHSIG, SIGTERM);
    if (getppid() == 1)
        return 0;
    avr_global_logger_set(quiet_logger);

    avr = avr_make_mcu_by_name("atmega2560");
    if (!avr)
        die("simavr has no atmega2560");
    avr_init(avr);
    avr->log = verbose ? LOG_TRACE : LOG_ERROR;
    if (elf) {
        elf_firmware_t fw;
        memset(&fw, 0, sizeof fw);
        if (elf_read_firmware(elf, &fw) != 0)
            die("cannot read firmware %s", elf);
        fw.frequency = 16000000;
        avr_load_firmware(avr, &fw);
    }
    if (flash_in) {
        FILE *f = fopen(flash_in, "rb");
        if (!f)
            die("cannot open flash image %s: %s", flash_in, strerror(errno));
        size_t got = fread(avr->flash, 1, avr->flashend + 1, f);
        fclose(f);
        if (got != avr->flashend + 1)
            die("flash image %s has %zu bytes, the ATmega2560 has %u", flash_in, got,
                avr->flashend + 1);
    }
    if (boot) {
        /* BOOTRST programmed (a Mega's high fuse): reset jumps to the boot section */
        avr->reset_pc = load_hex(boot);
        avr->pc = avr->reset_pc;
    }
    avr->codeend = avr->flashend;
    avr->frequency = 16000000;
    avr->data[MCUSR_ADDR] |= 0x01; /* PORF: this is a power-on */
    avr->vcc = avr->avcc = avr->aref = 5000;
    avr->sleep = no_wall_sleep;

    uint32_t flags = 0;
    avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
    /* no stdio echo; and no usleep(1) on every poll of UCSR0A with nothing to
     * read (POLL_SLEEP): a polling bootloader ran ~60x slower than real time */
    flags &= ~(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
    avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
    uart_in_irq = avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                            uart_out_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                            uart_xon_hook, NULL);
    avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                            uart_xoff_hook, NULL);
    for (int ch = 0; ch < 5; ch++)
        adc_irq[ch] = avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + ch);

    char name[128];
    if (openpty(&pty_master, &pty_slave, name, NULL, NULL) < 0)
        die("openpty failed: %s", strerror(errno));
    struct termios tio;
    tcgetattr(pty_slave, &tio);
    cfmakeraw(&tio); /* no echo, no line discipline, before the host opens it */
    tcsetattr(pty_slave, TCSANOW, &tio);
    fcntl(pty_master, F_SETFL, fcntl(pty_master, F_GETFL) | O_NONBLOCK);
    int one = 1;
    if (ioctl(pty_master, TIOCPKT, &one) < 0)
        die("pty packet mode failed: %s", strerror(errno));
    /* pty_slave stays open here, so the master never reads EIO while the host
     * has not opened (or has closed and reopens) the port */

    struct hello_rec hello;
    memset(&hello, 0, sizeof hello);
    hello.magic = HELLO_MAGIC;
    hello.frequency = avr->frequency;
    hello.period_us = period_us;
    snprintf(hello.pty, sizeof hello.pty, "%.63s", name);
    if (!write_all(ctl_fd, &hello, sizeof hello))
        return 0;

    /* The controller's first command sets the analog inputs before the core
     * runs, so the firmware never samples an unconnected (0 V) transducer. */
    struct cmd_rec first;
    if (!read_all(ctl_fd, &first, sizeof first) || first.magic != CMD_MAGIC)
        die("no initial command record");
    for (int ch = 0; ch < 5; ch++)
        avr_raise_irq(adc_irq[ch], ((uint32_t)first.millivolts[ch] * 1024u + 511u) / 1023u);
    deliver_limit = first.host_tx_total;
    if (first.host_tx_total != NO_WAIT)
        while ((int32_t)(first.host_tx_total - pty_read_total) > 0)
            pty_read_available(50);
    pump_uart();

    period_cycles = (uint32_t)avr_usec_to_cycles(avr, period_us);
    avr_cycle_timer_register(avr, period_cycles, period_timer, NULL);

    uint32_t period = 0;
    uint64_t last_cycle = avr->cycle, last_asleep = 0;
    double t_start = now_s();
    int last_state = cpu_Running;
    /* 256 KiB of flash = 128 Ki instruction words */
    uint64_t *hist = profile ? calloc(1u << 17, sizeof *hist) : NULL;
    for (;;) {
        uint32_t pc = avr->pc;
        uint64_t c0 = avr->cycle, s0 = asleep_cycles;
        int state = avr_run(avr);
        /* a reset (the only thing that drops our timer) leaves the PC at 0;
         * walking the timer list only then keeps the check off the hot path */
        if (avr->pc == avr->reset_pc && !period_due && !period_timer_armed()) {
            /* simavr's watchdog resets the core from inside a cycle timer,
             * and a reset drops every cycle timer, ours too: count the reset
             * and re-arm on the next period boundary */
            resets++;
            rearm_period_timer();
        }
        if (hist)
            hist[(pc >> 1) & ((1u << 17) - 1)] += (avr->cycle - c0) - (asleep_cycles - s0);
        if (state == cpu_Done || state == cpu_Crashed) {
            /* the AVR watchdog (or a crash) stopped the core: a real chip
             * resets, so do the same, and count it */
            avr_reset(avr); /* the check below re-arms the period timer */
            state = avr->state;
        }
        last_state = state;
        if (!period_due)
            continue;
        period_due = 0;
        period++;

        struct state_rec st;
        st.magic = STATE_MAGIC;
        st.period = period;
        st.cycle = avr->cycle;
        valve_duties(st.duty);
        st.awake_cycles = (uint32_t)((avr->cycle - last_cycle) - (asleep_cycles - last_asleep));
        last_cycle = avr->cycle;
        last_asleep = asleep_cycles;
        st.uart_tx_total = uart_tx_total;
        st.uart_rx_total = uart_rx_total;
        st.mcu_state = (uint8_t)last_state;
        st.resets = resets;
        st.dropped = dropped;
        st.uart_baud = uart_baud();
        st.pc = avr->pc;
        pty_flush_out();
        if (!write_all(ctl_fd, &st, sizeof st))
            break;

        struct cmd_rec cmd;
        if (!read_all(ctl_fd, &cmd, sizeof cmd))
            break;
        if (cmd.magic != CMD_MAGIC)
            die("bad command record (magic %08x)", cmd.magic);
        if (cmd.flags & CMD_QUIT)
            break;
        if (cmd.flags & CMD_RESET_BROWNOUT)
            chip_reset(0x04); /* BORF */
        else if (cmd.flags & CMD_RESET_EXTERNAL)
            chip_reset(0x02); /* EXTRF */
        for (int ch = 0; ch < 5; ch++) {
            /* simavr's ADC converts with x1023 where the datasheet has x1024
             * (ADC = Vin * 1024 / Vref); scale so the simulated chip reads
             * what a real one would */
            uint32_t mv = ((uint32_t)cmd.millivolts[ch] * 1024u + 511u) / 1023u;
            avr_raise_irq(adc_irq[ch], mv);
        }
        deliver_limit = cmd.host_tx_total; /* NO_WAIT: no limit */
        if (cmd.host_tx_total != NO_WAIT) {
            double give_up = now_s() + 5.0;
            while ((int32_t)(cmd.host_tx_total - pty_read_total) > 0 && now_s() < give_up)
                pty_read_available(50);
        } else {
            pty_read_available(0);
        }
        if (reset_requested) {
            reset_requested = 0;
            chip_reset(0x02); /* EXTRF: DTR pulled RESET low */
        }
        pump_uart();
        if (paced > 0) {
            double target = t_start + (double)period * period_us * 1e-6 / paced;
            double wait = target - now_s();
            if (wait > 0) {
                struct timespec ts = { (time_t)wait, (long)((wait - (time_t)wait) * 1e9) };
                nanosleep(&ts, NULL);
            }
        }
    }
    if (hist) {
        FILE *f = fopen(profile, "w");
        if (f) {
            for (uint32_t i = 0; i < (1u << 17); i++)
                if (hist[i])
                    fprintf(f, "%x %llu\n", i, (unsigned long long)hist[i]);
            fclose(f);
        }
        free(hist);
    }
    if (flash_out) {
        FILE *f = fopen(flash_out, "wb");
        if (!f || fwrite(avr->flash, 1, avr->flashend + 1, f) != avr->flashend + 1)
            die("cannot write flash image %s", flash_out);
        fclose(f);
    }
    close(pty_master);
    close(pty_slave);
    return 0;
}
