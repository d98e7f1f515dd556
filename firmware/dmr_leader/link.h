// The DMR link, robot side: Digi XBee API frames (or the transparent framing) in, the 7-byte
// DMR command out. Plain C++, no hardware access, no dynamic allocation: the same code runs in
// the firmware and in the host-side unit build.
//
// API frame (Digi "API Operation" frame format): 0x7E | length u16 big-endian | frame data |
// checksum, checksum = 0xFF - (sum of frame data & 0xFF). API mode 2 escapes 0x7E 0x7D 0x11 0x13
// after the start byte as 0x7D, byte ^ 0x20. Frames acted on: 0x10 Transmit Request (PC to this
// radio, as in simulation or a direct cable: 0x10 | id | dest64 | dest16 | radius | options | RF
// data) and 0x90 Receive Packet (from this robot's radio: 0x90 | src64 | src16 | options | RF
// data). The RF data is the DMR payload: version 1 | sequence | flags (bit 0 motors enabled) |
// u_R i16 LE mV | u_L i16 LE mV.
#pragma once
#include <stdint.h>

namespace dmr {

const uint8_t START = 0x7E, ESCAPE = 0x7D, TRANSPARENT_START = 0xA5;
const uint8_t TX_REQUEST = 0x10, TX_STATUS = 0x8B, RX_PACKET = 0x90;
const uint8_t PAYLOAD_VERSION = 1, PAYLOAD_SIZE = 7, FLAG_ENABLED = 0x01;
const uint16_t MAX_FRAME = 64;  // longer frames are garbage: resynchronise

struct Command {
  uint8_t sequence;
  bool enabled;
  int16_t right_mv, left_mv;
};

enum class Event : uint8_t { None, Command, Rejected };

class FrameParser {
 public:
  // mode: 2 (API, escaped), 1 (API), 0 (transparent)
  FrameParser(uint8_t mode, uint64_t address) : mode_(mode), address_(address) {}

  // Feed one byte; returns Event::Command with `command` filled when a valid command completes.
  Event feed(uint8_t byte);

  Command command{};
  uint8_t status_id = 0;  // a 0x10 that asked for a Transmit Status (frame id != 0), else 0
  uint16_t bad_checksums = 0, rejected = 0, dropped = 0;

 private:
  enum class State : uint8_t { Wait, LengthHigh, LengthLow, Data, Checksum };
  Event finish();
  Event decode(const uint8_t* rf, uint16_t size);

  uint8_t mode_;
  uint64_t address_;
  State state_ = State::Wait;
  bool escaped_ = false;
  uint16_t length_ = 0, count_ = 0;
  uint8_t sum_ = 0;
  uint8_t data_[MAX_FRAME];
};

// The frame data of a 0x8B Transmit Status with success, as a radio answers a 0x10, written
// into out (escaped per mode); returns its length.
uint8_t transmit_status(uint8_t frame_id, uint8_t mode, uint8_t* out);

// |mv| / supply as an 8-bit PWM duty, rounded.
uint8_t duty(int16_t mv, int16_t supply_mv);

}  // namespace dmr
