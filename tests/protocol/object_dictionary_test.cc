#include "snake/protocol/object_dictionary.h"

#include <cmath>
#include <cstring>
#include <set>
#include <stdexcept>

#include <gtest/gtest.h>

#include "snake/common/bytes.h"
#include "snake/protocol/limits.h"

namespace snake::protocol::od {
namespace {

using sdo::Abort;

TEST(ObjectDictionaryTest, SnakeEntriesAreSortedUniqueAndDefaultsInRange) {
  const auto entries = SnakeModuleEntries();
  ASSERT_FALSE(entries.empty());
  for (size_t i = 1; i < entries.size(); ++i) {
    const bool ordered = entries[i - 1].index < entries[i].index ||
                         (entries[i - 1].index == entries[i].index &&
                          entries[i - 1].subindex < entries[i].subindex);
    EXPECT_TRUE(ordered) << std::hex << entries[i].index << ":" << int(entries[i].subindex);
  }
  EXPECT_NO_THROW(Store{entries});  // the constructor checks defaults against ranges
}

// CiA 301: a record's sub-index 0 holds the highest sub-index, and every sub-index up to it
// exists.
TEST(ObjectDictionaryTest, RecordsDeclareTheirHighestSubindex) {
  Store store(SnakeModuleEntries());
  std::set<uint16_t> indices;
  for (const Entry& e : SnakeModuleEntries()) indices.insert(e.index);
  for (uint16_t index : indices) {
    const Entry* sub0 = store.Find(index, 0);
    ASSERT_NE(sub0, nullptr) << std::hex << index;
    int count = 0;
    for (const Entry& e : SnakeModuleEntries()) count += e.index == index ? 1 : 0;
    if (count == 1) continue;  // a plain variable
    EXPECT_EQ(sub0->access, Access::kConst);
    const int highest = static_cast<int>(*store.GetNumber(index, 0));
    EXPECT_EQ(highest, count - 1) << std::hex << index;
    for (int s = 1; s <= highest; ++s) {
      EXPECT_NE(store.Find(index, static_cast<uint8_t>(s)), nullptr) << std::hex << index << ":" << s;
    }
  }
}

TEST(ObjectDictionaryTest, RemoteReadsAndWritesFollowTheTable) {
  Store store(SnakeModuleEntries());
  uint8_t buf[64];
  size_t size = 0;
  // Defaults: lifetime 250 ms, heartbeat 100 ms, spring constant 8 N*m/rad.
  ASSERT_EQ(store.Read(kCommandLifetime, 0, buf, &size), Abort::kNone);
  EXPECT_EQ(size, 2u);
  EXPECT_EQ(LoadLe16(buf), 250);
  ASSERT_EQ(store.Read(kActuator, 1, buf, &size), Abort::kNone);
  EXPECT_EQ(LoadLeFloat(buf), 8.0f);

  uint8_t u16[2];
  StoreLe16(u16, 500);
  EXPECT_EQ(store.Write(kCommandLifetime, 0, u16), Abort::kNone);
  EXPECT_EQ(store.GetNumber(kCommandLifetime, 0), 500);
  StoreLe16(u16, 60001);
  EXPECT_EQ(store.Write(kCommandLifetime, 0, u16), Abort::kValueTooHigh);
  EXPECT_EQ(store.GetNumber(kCommandLifetime, 0), 500);  // unchanged

  uint8_t f32[4];
  StoreLeFloat(f32, 0.05f);
  EXPECT_EQ(store.Write(kActuator, 1, f32), Abort::kValueTooLow);
  StoreLeFloat(f32, NAN);
  EXPECT_EQ(store.Write(kTorqueGains, 1, f32), Abort::kInvalidValue);
  StoreLeFloat(f32, -1.0f);
  EXPECT_EQ(store.Write(kTorqueGains, 1, f32), Abort::kValueTooLow);
  StoreLeFloat(f32, 2.5f);
  EXPECT_EQ(store.Write(kTorqueGains, 1, f32), Abort::kNone);
  EXPECT_FLOAT_EQ(static_cast<float>(*store.GetNumber(kTorqueGains, 1)), 2.5f);

  EXPECT_EQ(store.Write(kIdentity, 4, f32), Abort::kReadOnly);
  EXPECT_EQ(store.Write(kIdentity, 0, f32), Abort::kReadOnly);  // const
  EXPECT_EQ(store.Read(kActions, 1, buf, &size), Abort::kWriteOnly);
  EXPECT_EQ(store.Read(0x6000, 0, buf, &size), Abort::kNoObject);
  EXPECT_EQ(store.Read(kIdentity, 5, buf, &size), Abort::kNoSubindex);

  // Actions accept only their documented values.
  uint8_t one = 1, two = 2;
  EXPECT_EQ(store.Write(kActions, 1, {&one, 1}), Abort::kNone);
  EXPECT_EQ(store.Write(kActions, 1, {&two, 1}), Abort::kValueTooHigh);
  uint8_t sig[4];
  StoreLe32(sig, kSaveSignature);
  EXPECT_EQ(store.Write(kActions, 3, sig), Abort::kNone);
  StoreLe32(sig, 0x12345678);
  EXPECT_EQ(store.Write(kActions, 3, sig), Abort::kValueTooLow);

  // Transmission types: TPDO1/2 are fixed at every SYNC, TPDO3/4 are 1..240.
  uint8_t t = 20;
  EXPECT_EQ(store.Write(0x1800, 2, {&t, 1}), Abort::kReadOnly);
  EXPECT_EQ(store.Write(0x1803, 2, {&t, 1}), Abort::kNone);
  t = 0;
  EXPECT_EQ(store.Write(0x1803, 2, {&t, 1}), Abort::kValueTooLow);
}

// The object dictionary and the protobuf validator accept the same ranges (limits.h).
TEST(ObjectDictionaryTest, GainRangesComeFromTheSharedLimits) {
  Store store(SnakeModuleEntries());
  for (uint16_t loop : {kPositionGains, kVelocityGains, kTorqueGains}) {
    EXPECT_EQ(store.Find(loop, 1)->max, limits::kGainKp.max);
    EXPECT_EQ(store.Find(loop, 3)->max, limits::kGainKd.max);
    EXPECT_EQ(store.Find(loop, 6)->max, limits::kGainOutputMax.max);
  }
  EXPECT_EQ(store.Find(kActuator, 1)->min, limits::kSpringConstant_Nm_rad.min);
  EXPECT_EQ(store.Find(kCommandLifetime, 0)->max, limits::kMaxCommandLifetime_ms);
}

TEST(ObjectDictionaryTest, StringsAreBoundedAndLocalSettersBypassAccess) {
  Store store(SnakeModuleEntries());
  EXPECT_TRUE(store.SetString(kModuleInfo, 2, "snake-fw 0.1.0"));
  EXPECT_EQ(store.GetString(kModuleInfo, 2), "snake-fw 0.1.0");
  EXPECT_TRUE(store.SetString(kModuleInfo, 2, std::string(100, 'x')));
  EXPECT_EQ(store.GetString(kModuleInfo, 2)->size(), 32u);  // truncated to max_size
  EXPECT_FALSE(store.SetString(kIdentity, 1, "x"));         // not a string
  EXPECT_FALSE(store.SetNumber(0x6000, 0, 1));              // absent
  EXPECT_TRUE(store.SetNumber(kIdentity, 4, 0xdeadbeef));   // read-only remotely, not locally
  EXPECT_EQ(store.GetNumber(kIdentity, 4), 0xdeadbeef);
  EXPECT_FALSE(store.GetNumber(kModuleInfo, 2).has_value());
}

TEST(ObjectDictionaryTest, WriteHookCanRefuseAndSeesTheEntry) {
  Store store(SnakeModuleEntries());
  int calls = 0;
  store.set_write_hook([&](const Entry& e, std::span<const uint8_t>) {
    ++calls;
    return e.index == kActions ? Abort::kDeviceState : Abort::kNone;
  });
  uint8_t one = 1;
  EXPECT_EQ(store.Write(kActions, 1, {&one, 1}), Abort::kDeviceState);
  uint8_t u16[2];
  StoreLe16(u16, 300);
  EXPECT_EQ(store.Write(kCommandLifetime, 0, u16), Abort::kNone);
  EXPECT_EQ(calls, 2);
  StoreLe16(u16, 60001);
  EXPECT_EQ(store.Write(kCommandLifetime, 0, u16), Abort::kValueTooHigh);
  EXPECT_EQ(calls, 2);  // range checks come first
}

TEST(ObjectDictionaryTest, ConstructorRejectsBadTables) {
  const Entry dup[] = {
      {0x2000, 1, Type::kU8, Access::kRw, "a", "", 0, 10, 0, 0},
      {0x2000, 1, Type::kU8, Access::kRw, "b", "", 0, 10, 0, 0},
  };
  EXPECT_THROW(Store{dup}, std::invalid_argument);
  const Entry bad_default[] = {{0x2000, 1, Type::kU8, Access::kRw, "a", "", 0, 10, 11, 0}};
  try {
    Store s{bad_default};
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(), "object dictionary: default of 'a' lies outside its range");
  }
}

TEST(ObjectDictionaryTest, NumberCodecsForEveryType) {
  uint8_t b[4];
  EncodeNumber(Type::kI16, -2, b);
  EXPECT_EQ(b[0], 0xfe);
  EXPECT_EQ(b[1], 0xff);
  EXPECT_EQ(DecodeNumber(Type::kI16, b), -2);
  EncodeNumber(Type::kI32, -100000, b);
  EXPECT_EQ(DecodeNumber(Type::kI32, b), -100000);
  EncodeNumber(Type::kI8, -5, b);
  EXPECT_EQ(DecodeNumber(Type::kI8, b), -5);
  EncodeNumber(Type::kBoolean, 3, b);
  EXPECT_EQ(b[0], 1);
  EncodeNumber(Type::kU32, 4000000000.0, b);
  EXPECT_EQ(DecodeNumber(Type::kU32, b), 4000000000.0);
  EXPECT_EQ(TypeSize(Type::kReal32), 4u);
  EXPECT_EQ(TypeSize(Type::kVisibleString), 0u);
  EXPECT_EQ(TypeName(Type::kU16), "UNSIGNED16");
}

}  // namespace
}  // namespace snake::protocol::od
