#include "link.h"

namespace dmr {

Event FrameParser::feed(uint8_t byte) {
  if (mode_ == 2 && byte == START) {  // mode 2 escapes every 0x7E inside a frame: a new frame starts
    if (state_ != State::Wait) dropped++;
    state_ = State::LengthHigh;
    escaped_ = false;
    length_ = count_ = sum_ = 0;
    return Event::None;
  }
  if (state_ == State::Wait) {  // modes 1 and 0 send start bytes unescaped inside frames too
    if (byte == (mode_ == 0 ? TRANSPARENT_START : START)) {
      state_ = mode_ == 0 ? State::LengthLow : State::LengthHigh;  // transparent: one length byte
      length_ = count_ = sum_ = 0;
    }
    return Event::None;
  }
  if (mode_ == 2) {
    if (escaped_) {
      byte ^= 0x20;
      escaped_ = false;
    } else if (byte == ESCAPE) {
      escaped_ = true;
      return Event::None;
    }
  }
  switch (state_) {
    case State::LengthHigh:
      length_ = uint16_t(byte) << 8;
      state_ = State::LengthLow;
      break;
    case State::LengthLow:
      length_ |= byte;
      if (length_ == 0 || length_ > MAX_FRAME) {
        dropped++;
        state_ = State::Wait;
      } else {
        state_ = State::Data;
      }
      break;
    case State::Data:
      data_[count_++] = byte;
      sum_ += byte;
      if (count_ == length_) state_ = State::Checksum;
      break;
    case State::Checksum:
      state_ = State::Wait;
      if (uint8_t(0xFF - sum_) != byte) {  // never act on a frame with a bad checksum
        bad_checksums++;
        return Event::None;
      }
      return finish();
    case State::Wait:
      break;
  }
  return Event::None;
}

Event FrameParser::finish() {
  status_id = 0;
  if (mode_ == 0) return decode(data_, length_);
  if (data_[0] == TX_REQUEST && length_ >= 14) {
    uint64_t dest = 0;
    for (uint8_t i = 0; i < 8; i++) dest = (dest << 8) | data_[2 + i];
    if (dest != address_ && dest != 0xFFFFULL) return Event::None;  // for another robot
    Event e = decode(data_ + 14, length_ - 14);
    if (e == Event::Command) status_id = data_[1];
    return e;
  }
  if (data_[0] == RX_PACKET && length_ >= 12) return decode(data_ + 12, length_ - 12);
  return Event::None;  // status frames, AT responses: nothing for the motors
}

Event FrameParser::decode(const uint8_t* rf, uint16_t size) {
  if (size != PAYLOAD_SIZE || rf[0] != PAYLOAD_VERSION) {
    rejected++;
    return Event::Rejected;
  }
  const int16_t right = int16_t(uint16_t(rf[3]) | uint16_t(rf[4]) << 8);
  const int16_t left = int16_t(uint16_t(rf[5]) | uint16_t(rf[6]) << 8);
  if (right > 5000 || right < -5000 || left > 5000 || left < -5000) {  // out of range: refused
    rejected++;
    return Event::Rejected;
  }
  command = Command{rf[1], (rf[2] & FLAG_ENABLED) != 0, right, left};
  return Event::Command;
}

static uint8_t put(uint8_t byte, uint8_t mode, uint8_t* out, uint8_t n) {
  if (mode == 2 && (byte == START || byte == ESCAPE || byte == 0x11 || byte == 0x13)) {
    out[n++] = ESCAPE;
    byte ^= 0x20;
  }
  out[n++] = byte;
  return n;
}

uint8_t transmit_status(uint8_t frame_id, uint8_t mode, uint8_t* out) {
  // 0x8B | frame id | 16-bit address 0xFFFE | retries 0 | delivery 0 (success) | discovery 0
  const uint8_t data[7] = {TX_STATUS, frame_id, 0xFF, 0xFE, 0, 0, 0};
  uint8_t n = 0, sum = 0;
  out[n++] = START;
  n = put(0, mode, out, n);
  n = put(sizeof data, mode, out, n);
  for (uint8_t b : data) {
    n = put(b, mode, out, n);
    sum += b;
  }
  return put(uint8_t(0xFF - sum), mode, out, n);
}

uint8_t duty(int16_t mv, int16_t supply_mv) {
  int32_t m = mv < 0 ? -int32_t(mv) : mv;
  int32_t d = (m * 255 + supply_mv / 2) / supply_mv;
  return d > 255 ? 255 : uint8_t(d);
}

}  // namespace dmr
