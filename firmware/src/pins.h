/*
 * softcath pin map of the Arduino Mega 2560: one table for the firmware
 * (main.c), the simavr harness (harness/softcath_harness.c), and the pin
 * table and wiring diagram of docs/hardware.md (softcath.hardware.pins reads
 * this file; tests/test_hardware_pins.py checks that the diagram and the
 * table are the ones this file gives).
 *
 * VALVE(signal, muscle, kind, timer, channel, port, bit, arduino, rest)
 *   muscle   0, 1, 2 = R, G, B
 *   kind     FILL or BLEED
 *   timer, channel: the 16-bit timer and compare unit whose PWM (2 kHz)
 *            drives the valve's current driver, on pin OC<timer><channel>,
 *            which is P<port><bit>, Arduino pin <arduino>
 *   rest     what the driver's input does while the pin is not driven (reset,
 *            the bootloader, brown-out): PULL_DOWN shuts a fill valve,
 *            PULL_UP opens a bleed valve, so the board comes up vented
 *
 * Why these pins: D13 (PB7, OC1C) is the board's LED, and the stock
 * bootloader drives and blinks it for about a second after every reset; a
 * valve there opens on every reset. The fill valves are on Timer4
 * (D6-D8), the bleed valves on Timer3 (D5, D2, D3); the bootloader touches
 * none of them.
 *
 * ANALOG(signal, index, channel, arduino)
 *   index    position in the firmware's sample array (fw_tick's adc[])
 *   channel  ADC multiplexer channel, Arduino pin <arduino>
 */
#ifndef SOFTCATH_PINS_H
#define SOFTCATH_PINS_H

#define SOFTCATH_VALVES(VALVE) \
    VALVE(FILL_R,  0, FILL,  4, A, H, 3, D6, PULL_DOWN) \
    VALVE(FILL_G,  1, FILL,  4, B, H, 4, D7, PULL_DOWN) \
    VALVE(FILL_B,  2, FILL,  4, C, H, 5, D8, PULL_DOWN) \
    VALVE(BLEED_R, 0, BLEED, 3, A, E, 3, D5, PULL_UP) \
    VALVE(BLEED_G, 1, BLEED, 3, B, E, 4, D2, PULL_UP) \
    VALVE(BLEED_B, 2, BLEED, 3, C, E, 5, D3, PULL_UP)

/* the timers the valves use, each in fast PWM mode 14 */
#define SOFTCATH_VALVE_TIMERS(TIMER) TIMER(3) TIMER(4)

#define SOFTCATH_ANALOG(ANALOG) \
    ANALOG(PRESSURE_R, 0, 0, A0) \
    ANALOG(PRESSURE_G, 1, 1, A1) \
    ANALOG(PRESSURE_B, 2, 2, A2) \
    ANALOG(STICK_X,    3, 3, A3) \
    ANALOG(STICK_Y,    4, 4, A4)

#endif
