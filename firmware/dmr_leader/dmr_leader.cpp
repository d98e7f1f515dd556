// DMR leader firmware (ATmega328P at 16 MHz: Arduino Uno or Nano): XBee frames in on the UART,
// two DC motors out through an H-bridge. Plain avr-libc, no Arduino core, so that the ELF the
// tests run in simavr is the one `make upload` flashes.
//
// Safety: motors off at start, when the motors-enabled flag is clear, and when no valid frame
// has come for DMR_WATCHDOG_MS; a frame with a bad checksum, an unknown payload version or an
// out-of-range voltage is never applied.
#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "config.h"
#include "link.h"

static volatile uint32_t ms = 0;
static volatile uint8_t rx[128];
static volatile uint8_t rx_head = 0, rx_tail = 0;

ISR(TIMER2_COMPA_vect) { ms++; }  // 1 kHz

ISR(USART_RX_vect) {
  const uint8_t byte = UDR0;
  const uint8_t next = (rx_head + 1) & 127;
  if (next != rx_tail) {  // full: drop (a frame then fails its checksum and is not applied)
    rx[rx_head] = byte;
    rx_head = next;
  }
}

static uint32_t now_ms() {
  uint32_t t;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { t = ms; }
  return t;
}

static void uart_init() {
  const uint16_t ubrr = (F_CPU / (8UL * DMR_BAUD)) - 1;  // double speed: 57600 baud within 0.8 %
  UBRR0H = ubrr >> 8;
  UBRR0L = ubrr & 0xFF;
  UCSR0A = _BV(U2X0);
  UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
  UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);  // 8N1
}

static void uart_write(const uint8_t* data, uint8_t n) {
  for (uint8_t i = 0; i < n; i++) {
    while (!(UCSR0A & _BV(UDRE0))) {
    }
    UDR0 = data[i];
  }
}

static void pin(volatile uint8_t& port, uint8_t bit, bool high) {
  if (high)
    port |= _BV(bit);
  else
    port &= ~_BV(bit);
}

static void motors_init() {
  DDRD |= _BV(PD5) | _BV(PD6) | _BV(PD7);
  DDRB |= _BV(PB0) | _BV(PB1) | _BV(PB2);
  TCCR0A = _BV(COM0A1) | _BV(COM0B1) | _BV(WGM01) | _BV(WGM00);  // fast PWM, non-inverting
  TCCR0B = _BV(CS01);                                           // /8: 7.8 kHz
  OCR0A = OCR0B = 0;
  TCCR2A = _BV(WGM21);  // CTC at 1 kHz: 16 MHz / 64 / 250
  TCCR2B = _BV(CS22);
  OCR2A = 249;
  TIMSK2 = _BV(OCIE2A);
}

// Signed millivolts to direction pins and duty; 0 = both inputs low (coast) at zero duty.
static void drive(int16_t right_mv, int16_t left_mv) {
  pin(RIGHT_IN1_PORT, RIGHT_IN1_BIT, right_mv > 0);
  pin(RIGHT_IN2_PORT, RIGHT_IN2_BIT, right_mv < 0);
  pin(LEFT_IN1_PORT, LEFT_IN1_BIT, left_mv > 0);
  pin(LEFT_IN2_PORT, LEFT_IN2_BIT, left_mv < 0);
  OCR0A = dmr::duty(right_mv, DMR_SUPPLY_MV);
  OCR0B = dmr::duty(left_mv, DMR_SUPPLY_MV);
}

int main() {
  uart_init();
  motors_init();
  drive(0, 0);
  sei();
  dmr::FrameParser parser(DMR_API_MODE, DMR_ADDRESS64);
  uint32_t last_valid = 0;
  bool running = false;
  uint8_t status[24];
  for (;;) {
    while (rx_tail != rx_head) {
      const uint8_t byte = rx[rx_tail];
      rx_tail = (rx_tail + 1) & 127;
      if (parser.feed(byte) != dmr::Event::Command) continue;
      const dmr::Command& c = parser.command;
      if (c.enabled)
        drive(c.right_mv, c.left_mv);
      else
        drive(0, 0);
      running = c.enabled;
      last_valid = now_ms();
      if (parser.status_id && DMR_API_MODE != 0) uart_write(status, dmr::transmit_status(parser.status_id, DMR_API_MODE, status));
    }
    if (running && now_ms() - last_valid > DMR_WATCHDOG_MS) {  // the link went quiet: stop
      drive(0, 0);
      running = false;
    }
  }
}
