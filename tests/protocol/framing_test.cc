#include "snake/protocol/framing.h"

#include <random>
#include <sstream>
#include <string>
#include <vector>

#include <google/protobuf/io/zero_copy_stream_impl_lite.h>
#include <google/protobuf/util/delimited_message_util.h>
#include <gtest/gtest.h>

#include "snake/common/hex.h"
#include "snake/testing/limit_malloc.h"
#include "snake/v1/meta.pb.h"

namespace snake::protocol {
namespace {

using Bytes = std::vector<uint8_t>;

Bytes Cobs(const Bytes& in) {
  Bytes out(CobsMaxEncodedSize(in.size()));
  out.resize(CobsEncode(in, out));
  return out;
}

Bytes Range(int first, int last) {
  Bytes b;
  for (int v = first; v <= last; ++v) b.push_back(static_cast<uint8_t>(v));
  return b;
}

Bytes Cat(Bytes a, const Bytes& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

// The published COBS examples (Cheshire & Baker; the Wikipedia table).
TEST(CobsTest, PublishedVectors) {
  EXPECT_EQ(ToHex(Cobs({0x00})), "0101");
  EXPECT_EQ(ToHex(Cobs({0x00, 0x00})), "010101");
  EXPECT_EQ(ToHex(Cobs({0x00, 0x11, 0x00})), "01021101");
  EXPECT_EQ(ToHex(Cobs({0x11, 0x22, 0x00, 0x33})), "0311220233");
  EXPECT_EQ(ToHex(Cobs({0x11, 0x22, 0x33, 0x44})), "0511223344");
  EXPECT_EQ(ToHex(Cobs({0x11, 0x00, 0x00, 0x00})), "0211010101");
  EXPECT_EQ(Cobs(Range(0x01, 0xfe)), Cat({0xff}, Range(0x01, 0xfe)));
  EXPECT_EQ(Cobs(Range(0x00, 0xfe)), Cat({0x01, 0xff}, Range(0x01, 0xfe)));
  EXPECT_EQ(Cobs(Range(0x01, 0xff)), Cat(Cat({0xff}, Range(0x01, 0xfe)), {0x02, 0xff}));
  EXPECT_EQ(Cobs(Cat(Range(0x02, 0xff), {0x00})),
            Cat(Cat({0xff}, Range(0x02, 0xff)), {0x01, 0x01}));
  EXPECT_EQ(Cobs(Cat(Range(0x03, 0xff), {0x00, 0x01})),
            Cat(Cat({0xfe}, Range(0x03, 0xff)), {0x02, 0x01}));
}

TEST(CobsTest, DecodeInvertsEncodeForRandomInputs) {
  std::mt19937 rng(5);
  for (int trial = 0; trial < 500; ++trial) {
    Bytes in(rng() % 800);
    for (auto& b : in) b = static_cast<uint8_t>(rng() % 4 == 0 ? 0 : rng());
    const Bytes enc = Cobs(in);
    EXPECT_LE(enc.size(), CobsMaxEncodedSize(in.size()));
    for (uint8_t b : enc) ASSERT_NE(b, 0);
    Bytes dec(in.size() + 1);
    const ptrdiff_t n = CobsDecode(enc, dec);
    ASSERT_EQ(n, static_cast<ptrdiff_t>(in.size()));
    dec.resize(static_cast<size_t>(n));
    EXPECT_EQ(dec, in);
  }
}

TEST(CobsTest, DecodeRejectsInvalidEncodings) {
  Bytes out(16);
  EXPECT_EQ(CobsDecode(ParseHex("05112233"), out), -1);  // code points past the end
  EXPECT_EQ(CobsDecode(ParseHex("021100"), out), -1);    // zero inside a frame
  Bytes tiny(1);
  EXPECT_EQ(CobsDecode(ParseHex("0311220233"), tiny), -1);  // output too small
  EXPECT_EQ(CobsEncode(Bytes(10, 1), tiny), 0u);
}

TEST(Crc32Test, CheckValue) {
  const std::string s = "123456789";
  EXPECT_EQ(Crc32({reinterpret_cast<const uint8_t*>(s.data()), s.size()}), 0xcbf43926u);
}

// The payload of `command { position_rad: 0.25 }`: field 2 (command), length 5, field 1
// fixed32 0x3e800000. Its CRC-32 is 0x3f92827b (little-endian 7b 82 92 3f).
const Bytes kPayload = {0x12, 0x05, 0x0d, 0x00, 0x00, 0x80, 0x3e};

TEST(SerialFramingTest, GoldenFrame) {
  Bytes frame(SerialFrameMaxSize(kPayload.size()));
  frame.resize(EncodeSerialFrame(kPayload, frame));
  EXPECT_EQ(ToHex(frame), "0412050d0107803e7b82923f00");
  // The empty message is a valid frame too: CRC 0 -> COBS of four zeros.
  Bytes empty(SerialFrameMaxSize(0));
  empty.resize(EncodeSerialFrame({}, empty));
  EXPECT_EQ(ToHex(empty), "010101010100");
}

struct Collected {
  std::vector<Bytes> frames;
  int invalid = 0;
};

template <typename Parser>
Collected FeedInChunks(Parser& parser, const Bytes& stream, std::mt19937& rng, size_t max_chunk) {
  Collected c;
  size_t pos = 0;
  while (pos < stream.size()) {
    const size_t n = std::min(stream.size() - pos, 1 + rng() % max_chunk);
    const uint8_t* p = stream.data() + pos;
    const uint8_t* end = p + n;
    while (p != end) {
      const auto [result, next] = parser.Consume(p, end);
      EXPECT_GT(next, p);  // always makes progress
      p = next;
      if (result == FrameResult::kComplete) {
        c.frames.emplace_back(parser.payload().begin(), parser.payload().end());
      }
      if (result == FrameResult::kInvalid) ++c.invalid;
    }
    pos += n;
  }
  return c;
}

Bytes SerialFrame(const Bytes& payload) {
  Bytes f(SerialFrameMaxSize(payload.size()));
  f.resize(EncodeSerialFrame(payload, f));
  return f;
}

TEST(SerialFramingTest, ByteByByteAndRandomChunkings) {
  std::mt19937 rng(17);
  std::vector<Bytes> payloads;
  Bytes stream;
  for (int i = 0; i < 200; ++i) {
    Bytes p(rng() % 300);
    for (auto& b : p) b = static_cast<uint8_t>(rng() % 3 == 0 ? 0 : rng());
    payloads.push_back(p);
    stream = Cat(stream, SerialFrame(p));
  }
  for (size_t max_chunk : {size_t{1}, size_t{2}, size_t{7}, size_t{64}, size_t{5000}}) {
    SerialFrameParser parser;
    const Collected c = FeedInChunks(parser, stream, rng, max_chunk);
    EXPECT_EQ(c.invalid, 0) << max_chunk;
    EXPECT_EQ(c.frames, payloads) << max_chunk;
    EXPECT_EQ(parser.stats().frames, payloads.size());
    EXPECT_EQ(parser.stats().bytes, stream.size());
  }
}

TEST(SerialFramingTest, CorruptionIsCountedAndTheNextFrameSurvives) {
  const Bytes good = SerialFrame(kPayload);
  Bytes bad_crc = good;
  bad_crc[3] ^= 0x40;                                    // flip a payload bit
  Bytes truncated(good.begin(), good.begin() + 5);       // cut short, then a delimiter
  truncated.push_back(0x00);
  const Bytes bad_cobs = {0x09, 0x11, 0x22, 0x00};       // code runs past the delimiter
  const Bytes garbage = {0x05, 0xde, 0xad, 0xbe, 0xef, 0x00};  // valid COBS, CRC fails
  const Bytes short_frame = {0x02, 0x11, 0x00};          // shorter than a CRC
  Bytes stream = Cat(Cat(Cat(Cat(Cat(Cat(bad_crc, good), truncated), bad_cobs), garbage),
                         short_frame), good);
  std::mt19937 rng(1);
  SerialFrameParser parser;
  const Collected c = FeedInChunks(parser, stream, rng, 1);
  ASSERT_EQ(c.frames.size(), 2u);
  EXPECT_EQ(c.frames[0], kPayload);
  EXPECT_EQ(c.frames[1], kPayload);
  EXPECT_EQ(c.invalid, 5);
  EXPECT_EQ(parser.stats().bad_crc, 3u);  // bad_crc, truncated, garbage
  EXPECT_EQ(parser.stats().bad_cobs, 1u);
  EXPECT_EQ(parser.stats().too_short, 1u);
  EXPECT_EQ(parser.stats().errors(), 5u);
}

TEST(SerialFramingTest, OversizeIsDroppedWithoutGrowing) {
  SerialFrameParser parser(16);
  Bytes stream(5000, 0x55);  // far longer than any 16-byte frame, no delimiter until the end
  stream.push_back(0x00);
  stream = Cat(stream, SerialFrame({1, 2, 3}));
  std::mt19937 rng(2);
  const Collected c = FeedInChunks(parser, stream, rng, 100);
  EXPECT_EQ(c.invalid, 1);
  ASSERT_EQ(c.frames.size(), 1u);
  EXPECT_EQ(c.frames[0], (Bytes{1, 2, 3}));
  EXPECT_EQ(parser.stats().oversize, 1u);
  EXPECT_EQ(parser.stats().discarded_bytes, 5000u);
  // A payload just over the limit but short enough to fit the COBS buffer is caught too.
  SerialFrameParser p2(4);
  const Collected c2 = FeedInChunks(p2, SerialFrame({1, 2, 3, 4, 5}), rng, 1);
  EXPECT_EQ(c2.invalid, 1);
  EXPECT_TRUE(c2.frames.empty());
}

TEST(SerialFramingTest, ParsingAllocatesNothing) {
  SerialFrameParser parser;
  const Bytes stream = Cat(SerialFrame(kPayload), SerialFrame(Bytes(900, 7)));
  testing::LimitMalloc guard;
  const uint8_t* p = stream.data();
  const uint8_t* end = p + stream.size();
  int frames = 0;
  while (p != end) {
    const auto [r, next] = parser.Consume(p, end);
    p = next;
    frames += r == FrameResult::kComplete;
  }
  EXPECT_EQ(frames, 2);
  EXPECT_EQ(guard.allocations(), 0);
}

Bytes Delimited(const Bytes& payload) {
  Bytes f(DelimitedMaxSize(payload.size()));
  f.resize(EncodeDelimited(payload, f));
  return f;
}

TEST(DelimitedFramingTest, GoldenFrames) {
  EXPECT_EQ(ToHex(Delimited(kPayload)), "0712050d0000803e");
  EXPECT_EQ(ToHex(Delimited({})), "00");
  EXPECT_EQ(ToHex(Delimited(Bytes(300, 0xaa))).substr(0, 6), "ac02aa");  // varint 300 = ac 02
}

// Interoperability with protobuf's own delimited helpers, both ways.
TEST(DelimitedFramingTest, InteroperatesWithProtobufDelimitedUtil) {
  v1::MetaMessage m;
  m.mutable_command()->set_position_rad(0.25f);
  m.mutable_header()->set_sequence(300);
  std::ostringstream os;
  ASSERT_TRUE(google::protobuf::util::SerializeDelimitedToOstream(m, &os));
  os.flush();
  ASSERT_TRUE(google::protobuf::util::SerializeDelimitedToOstream(m, &os));
  const std::string wire = os.str();
  DelimitedParser parser;
  std::mt19937 rng(3);
  const Collected c = FeedInChunks(parser, Bytes(wire.begin(), wire.end()), rng, 1);
  ASSERT_EQ(c.frames.size(), 2u);
  v1::MetaMessage back;
  ASSERT_TRUE(back.ParseFromArray(c.frames[1].data(), static_cast<int>(c.frames[1].size())));
  EXPECT_EQ(back.header().sequence(), 300u);

  const std::string payload = m.SerializeAsString();
  const Bytes ours = Delimited(Bytes(payload.begin(), payload.end()));
  google::protobuf::io::ArrayInputStream in(ours.data(), static_cast<int>(ours.size()));
  v1::MetaMessage theirs;
  bool clean_eof = false;
  ASSERT_TRUE(google::protobuf::util::ParseDelimitedFromZeroCopyStream(&theirs, &in, &clean_eof));
  EXPECT_EQ(theirs.header().sequence(), 300u);
}

TEST(DelimitedFramingTest, ByteByByteAndRandomChunkings) {
  std::mt19937 rng(19);
  std::vector<Bytes> payloads;
  Bytes stream;
  for (int i = 0; i < 200; ++i) {
    Bytes p(rng() % 400);
    for (auto& b : p) b = static_cast<uint8_t>(rng());
    payloads.push_back(p);
    stream = Cat(stream, Delimited(p));
  }
  for (size_t max_chunk : {size_t{1}, size_t{3}, size_t{100}, size_t{100000}}) {
    DelimitedParser parser;
    const Collected c = FeedInChunks(parser, stream, rng, max_chunk);
    EXPECT_EQ(c.invalid, 0);
    EXPECT_EQ(c.frames, payloads);
  }
}

TEST(DelimitedFramingTest, OversizeIsSkippedExactlyAndBadPrefixesResync) {
  DelimitedParser parser(64);
  const Bytes big = Delimited(Bytes(1000, 0x00));  // well framed, over the limit
  const Bytes bad_prefix = {0xff, 0xff, 0xff, 0xff, 0xff};  // 5 continuation bytes
  const Bytes too_long = {0xff, 0xff, 0xff, 0xff, 0x7f};    // 5 bytes, value >= 2^32
  const Bytes stream = Cat(Cat(Cat(Cat(big, Delimited({9, 9})), bad_prefix), too_long),
                           Delimited({1, 2, 3}));
  std::mt19937 rng(4);
  const Collected c = FeedInChunks(parser, stream, rng, 1);
  ASSERT_EQ(c.frames.size(), 2u);
  EXPECT_EQ(c.frames[0], (Bytes{9, 9}));
  EXPECT_EQ(c.frames[1], (Bytes{1, 2, 3}));
  EXPECT_EQ(c.invalid, 3);
  EXPECT_EQ(parser.stats().oversize, 1u);
  EXPECT_EQ(parser.stats().bad_length, 2u);
  EXPECT_EQ(parser.stats().discarded_bytes, 1000u + 5u + 5u);
}

TEST(DelimitedFramingTest, RandomGarbageNeverCrashesOrGrows) {
  std::mt19937 rng(6);
  DelimitedParser parser(256);
  SerialFrameParser serial(256);
  Bytes noise(200000);
  for (auto& b : noise) b = static_cast<uint8_t>(rng());
  FeedInChunks(parser, noise, rng, 50);
  FeedInChunks(serial, noise, rng, 50);
  EXPECT_EQ(parser.stats().bytes, noise.size());
  EXPECT_EQ(serial.stats().bytes, noise.size());
  EXPECT_LE(parser.payload().size(), 256u);
  // Both still work afterwards.
  parser.Reset();
  serial.Reset();
  const Collected a = FeedInChunks(parser, Delimited(kPayload), rng, 1);
  const Collected b = FeedInChunks(serial, Cat({0x00}, SerialFrame(kPayload)), rng, 1);
  ASSERT_EQ(a.frames.size(), 1u);
  ASSERT_EQ(b.frames.size(), 1u);
}

}  // namespace
}  // namespace snake::protocol
