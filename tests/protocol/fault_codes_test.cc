#include "snake/protocol/fault_codes.h"

#include <string>

#include <gtest/gtest.h>

#include "snake/v1/faults.pb.h"

namespace snake::protocol {
namespace {

// The C++ enum mirrors faults.proto value by value, in both directions.
TEST(FaultCodesTest, MirrorsTheProtoEnumExactly) {
  const auto* descriptor = v1::FaultCode_descriptor();
  int known = 0;
  for (uint32_t v = 0; v < 64; ++v) {
    const bool in_proto = descriptor->FindValueByNumber(static_cast<int>(v)) != nullptr;
    EXPECT_EQ(IsKnownFaultCode(v), in_proto) << "code " << v;
    if (in_proto) {
      ++known;
      // Names agree too: FAULT_CODE_LIMIT_THERMAL_DERATE <-> "limit_thermal_derate".
      std::string proto_name = descriptor->FindValueByNumber(static_cast<int>(v))->name();
      proto_name = proto_name.substr(std::string("FAULT_CODE_").size());
      for (char& c : proto_name) c = static_cast<char>(std::tolower(c));
      EXPECT_EQ(FaultName(static_cast<FaultCode>(v)), proto_name);
    }
  }
  EXPECT_EQ(known, descriptor->value_count());
}

TEST(FaultCodesTest, FaultsAndLimitsAreSeparateRanges) {
  EXPECT_FALSE(IsFault(FaultCode::kNone));
  EXPECT_FALSE(IsLimit(FaultCode::kNone));
  EXPECT_TRUE(IsFault(FaultCode::kOverTemperature));
  EXPECT_TRUE(IsFault(FaultCode::kInternal));
  EXPECT_FALSE(IsLimit(FaultCode::kInternal));
  EXPECT_TRUE(IsLimit(FaultCode::kLimitThermalDerate));
  EXPECT_TRUE(IsLimit(FaultCode::kLimitBusVoltage));
  EXPECT_FALSE(IsFault(FaultCode::kLimitBusVoltage));
}

TEST(FaultCodesTest, MaskBitsFollowTheDocumentedRule) {
  EXPECT_EQ(FaultMaskBit(FaultCode::kNone), 0u);
  EXPECT_EQ(FaultMaskBit(FaultCode::kOverTemperature), 0x1u);      // bit c-1
  EXPECT_EQ(FaultMaskBit(FaultCode::kCommandExpired), 0x40u);
  EXPECT_EQ(FaultMaskBit(FaultCode::kLimitThermalDerate), 0x1u);   // bit c-32
  EXPECT_EQ(FaultMaskBit(FaultCode::kLimitBusVoltage), 0x40u);
  // Every known code fits the 16-bit masks of TPDO4.
  EXPECT_LE(kLastFaultCode, 16);
  EXPECT_LE(kLastLimitCode - kFirstLimitCode, 15);
}

}  // namespace
}  // namespace snake::protocol
