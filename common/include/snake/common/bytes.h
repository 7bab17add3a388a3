#pragma once

#include <cstdint>
#include <cstring>

// Little-endian loads and stores for wire codecs (CAN payloads are little-endian, CiA 301 7.1.2).
// They work on any host byte order and never read or write beyond the given bytes.
namespace snake {

inline void StoreLe16(uint8_t* p, uint16_t v) {
  p[0] = static_cast<uint8_t>(v);
  p[1] = static_cast<uint8_t>(v >> 8);
}
inline void StoreLe32(uint8_t* p, uint32_t v) {
  for (int i = 0; i < 4; ++i) p[i] = static_cast<uint8_t>(v >> (8 * i));
}
inline void StoreLe64(uint8_t* p, uint64_t v) {
  for (int i = 0; i < 8; ++i) p[i] = static_cast<uint8_t>(v >> (8 * i));
}
inline uint16_t LoadLe16(const uint8_t* p) {
  return static_cast<uint16_t>(p[0] | (p[1] << 8));
}
inline uint32_t LoadLe32(const uint8_t* p) {
  uint32_t v = 0;
  for (int i = 3; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}
inline uint64_t LoadLe64(const uint8_t* p) {
  uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}
inline void StoreLeFloat(uint8_t* p, float f) {
  uint32_t v = 0;
  std::memcpy(&v, &f, sizeof v);
  StoreLe32(p, v);
}
inline float LoadLeFloat(const uint8_t* p) {
  const uint32_t v = LoadLe32(p);
  float f = 0;
  std::memcpy(&f, &v, sizeof f);
  return f;
}

}  // namespace snake
