// Build-time configuration of the leader's firmware: link mode, pins, supply.
#pragma once

// Link framing, as the bridge's api_mode: 2 = XBee API with escaping (default), 1 = API without
// escaping, 0 = transparent radios (0xA5 | length | payload | checksum).
#ifndef DMR_API_MODE
#define DMR_API_MODE 2
#endif

#define DMR_BAUD 57600UL
#define DMR_ADDRESS64 0x0013A200400A0127ULL  // this robot's radio (a 0x10 to another address is ignored)
#define DMR_WATCHDOG_MS 500                  // motors off when no valid frame came for this long
#define DMR_SUPPLY_MV 6000                   // H-bridge supply: full duty gives this voltage
#define DMR_LIMIT_MV 5000                    // commands beyond +-this are refused, not clamped

// Motor pins of an L298N / TB6612-style H-bridge, ATmega328P names (Arduino pin numbers in
// brackets). PWM on Timer0: OC0A = PD6 [D6] right, OC0B = PD5 [D5] left. Direction pairs:
// right PD7 [D7] / PB0 [D8], left PB1 [D9] / PB2 [D10]. Forward: IN1 high, IN2 low.
#define RIGHT_IN1_PORT PORTD
#define RIGHT_IN1_BIT PD7
#define RIGHT_IN2_PORT PORTB
#define RIGHT_IN2_BIT PB0
#define LEFT_IN1_PORT PORTB
#define LEFT_IN1_BIT PB1
#define LEFT_IN2_PORT PORTB
#define LEFT_IN2_BIT PB2
