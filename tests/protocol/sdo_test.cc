#include "snake/protocol/sdo.h"

#include <random>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "snake/common/bytes.h"
#include "snake/protocol/object_dictionary.h"
#include "snake/testing/limit_malloc.h"

namespace snake::protocol::sdo {
namespace {

std::string Hex(const CanFrame& f) { return FormatCanFrame(f); }

// A small dictionary for transfer tests: a writable 1024-byte domain and the usual kinds.
const od::Entry kTestEntries[] = {
    {0x2500, 0, od::Type::kU8, od::Access::kConst, "highest", "", 1, 1, 1, 0},
    {0x2500, 1, od::Type::kOctetString, od::Access::kRw, "blob", "", 0, 0, 0, 1024},
    {0x2501, 0, od::Type::kU16, od::Access::kRw, "u16", "", 0, 1000, 7, 0},
    {0x2502, 0, od::Type::kU32, od::Access::kRo, "ro", "", 0, 1e9, 0x12345678, 0},
    {0x2503, 0, od::Type::kU8, od::Access::kWo, "wo", "", 0, 1, 0, 0},
};

class SdoPair : public ::testing::Test {
 protected:
  SdoPair() : store_(kTestEntries), server_(5, &store_) {}

  // Runs the client against the server until the client is no longer busy; returns the
  // number of request frames the client sent.
  int Run(CanFrame first) {
    int sent = 1;
    CanFrame request = first;
    while (client_.state() == Client::State::kBusy) {
      CanFrame reply;
      if (!server_.OnFrame(request, now_, &reply)) break;
      const Client::Step step = client_.OnFrame(reply, now_, &request);
      if (!step.send) break;
      ++sent;
    }
    return sent;
  }

  std::vector<uint8_t> Upload(uint16_t index, uint8_t sub) {
    CanFrame f;
    EXPECT_TRUE(client_.StartUpload(5, index, sub, now_, &f));
    Run(f);
    const auto d = client_.data();
    return {d.begin(), d.end()};
  }
  void Download(uint16_t index, uint8_t sub, const std::vector<uint8_t>& data) {
    CanFrame f;
    ASSERT_TRUE(client_.StartDownload(5, index, sub, data, now_, &f));
    Run(f);
  }

  double now_ = 100.0;
  od::Store store_;
  Server server_;
  Client client_;
};

TEST(SdoCodecTest, GoldenFrames) {
  Message m;
  m.command = Command::kDownloadInitiate;  // expedited write of u16 250 to 0x2200:0
  m.index = 0x2200;
  m.expedited = true;
  m.size_indicated = true;
  m.data_len = 2;
  m.data = {0xfa, 0x00};
  EXPECT_EQ(Hex(Encode(Direction::kClientToServer, 5, m)), "605#2b002200fa000000");

  Message r;
  r.command = Command::kDownloadInitiate;
  r.index = 0x2200;
  EXPECT_EQ(Hex(Encode(Direction::kServerToClient, 5, r)), "585#6000220000000000");

  Message u;
  u.command = Command::kUploadInitiate;
  u.index = 0x1018;
  u.subindex = 4;
  EXPECT_EQ(Hex(Encode(Direction::kClientToServer, 5, u)), "605#4018100400000000");

  Message a;
  a.command = Command::kAbort;
  a.index = 0x3000;
  a.abort_code = static_cast<uint32_t>(Abort::kNoObject);
  EXPECT_EQ(Hex(Encode(Direction::kServerToClient, 5, a)), "585#8000300000000206");

  Message seg;
  seg.command = Command::kDownloadSegment;
  seg.toggle = true;
  seg.last = true;
  seg.data_len = 3;
  seg.data = {'a', 'b', 'c'};
  EXPECT_EQ(Hex(Encode(Direction::kClientToServer, 5, seg)), "605#1961626300000000");
}

TEST(SdoCodecTest, DecodeRoundTripsEveryCommandInBothDirections) {
  for (Direction d : {Direction::kClientToServer, Direction::kServerToClient}) {
    for (int len = 0; len <= 7; ++len) {
      Message seg;
      seg.command = Command::kUploadSegment;
      if (d == Direction::kClientToServer) seg.command = Command::kDownloadSegment;
      seg.toggle = len % 2 == 1;
      seg.last = len == 3;
      seg.data_len = static_cast<uint8_t>(len);
      for (int i = 0; i < len; ++i) seg.data[static_cast<size_t>(i)] = static_cast<uint8_t>(i + 1);
      uint8_t node;
      Message back;
      ASSERT_EQ(Decode(d, Encode(d, 9, seg), &node, &back), DecodeStatus::kOk);
      EXPECT_EQ(back.command, seg.command);
      EXPECT_EQ(back.toggle, seg.toggle);
      EXPECT_EQ(back.last, seg.last);
      EXPECT_EQ(back.data_len, seg.data_len);
      EXPECT_EQ(node, 9);
    }
    for (int len = 1; len <= 4; ++len) {
      Message e;
      e.command = d == Direction::kClientToServer ? Command::kDownloadInitiate
                                                  : Command::kUploadInitiate;
      e.index = 0x2100;
      e.subindex = 3;
      e.expedited = true;
      e.size_indicated = true;
      e.data_len = static_cast<uint8_t>(len);
      uint8_t node;
      Message back;
      ASSERT_EQ(Decode(d, Encode(d, 1, e), &node, &back), DecodeStatus::kOk);
      EXPECT_EQ(back.data_len, len);
      EXPECT_EQ(back.index, 0x2100);
      EXPECT_EQ(back.subindex, 3);
    }
  }
}

TEST(SdoCodecTest, DecodeRejectsWhatIsNotAnSdo) {
  uint8_t node;
  Message m;
  EXPECT_EQ(Decode(Direction::kClientToServer, ParseCanFrame("585#4018100400000000"), &node, &m),
            DecodeStatus::kWrongId);
  EXPECT_EQ(Decode(Direction::kClientToServer, ParseCanFrame("605#40181004"), &node, &m),
            DecodeStatus::kBadLength);
  EXPECT_EQ(Decode(Direction::kClientToServer, ParseCanFrame("605#c018100400000000"), &node, &m),
            DecodeStatus::kUnsupported);  // block upload
  EXPECT_EQ(Decode(Direction::kClientToServer, ParseCanFrame("605#e018100400000000"), &node, &m),
            DecodeStatus::kMalformed);    // ccs 7 does not exist
  EXPECT_EQ(Decode(Direction::kClientToServer, ParseCanFrame("605#4118100400000000"), &node, &m),
            DecodeStatus::kMalformed);    // upload initiate with reserved bits set
}

TEST_F(SdoPair, ExpeditedUploadGoldenExchange) {
  CanFrame f;
  ASSERT_TRUE(client_.StartUpload(5, 0x2502, 0, now_, &f));
  EXPECT_EQ(Hex(f), "605#4002250000000000");
  CanFrame reply;
  ASSERT_TRUE(server_.OnFrame(f, now_, &reply));
  EXPECT_EQ(Hex(reply), "585#4302250078563412");
  const Client::Step s = client_.OnFrame(reply, now_, &f);
  EXPECT_FALSE(s.send);
  EXPECT_EQ(s.state, Client::State::kDone);
  ASSERT_EQ(client_.data().size(), 4u);
  EXPECT_EQ(LoadLe32(client_.data().data()), 0x12345678u);
}

TEST_F(SdoPair, SegmentedUploadGoldenExchange) {
  store_.SetString(0x2500, 1, "snake-fw 0.1.0");  // 14 bytes: two segments
  CanFrame f;
  ASSERT_TRUE(client_.StartUpload(5, 0x2500, 1, now_, &f));
  CanFrame reply;
  ASSERT_TRUE(server_.OnFrame(f, now_, &reply));
  EXPECT_EQ(Hex(reply), "585#410025010e000000");  // segmented, size 14
  ASSERT_TRUE(client_.OnFrame(reply, now_, &f).send);
  EXPECT_EQ(Hex(f), "605#6000000000000000");  // segment request, toggle 0
  ASSERT_TRUE(server_.OnFrame(f, now_, &reply));
  EXPECT_EQ(Hex(reply), "585#00736e616b652d66");  // "snake-f"
  ASSERT_TRUE(client_.OnFrame(reply, now_, &f).send);
  EXPECT_EQ(Hex(f), "605#7000000000000000");  // toggle 1
  ASSERT_TRUE(server_.OnFrame(f, now_, &reply));
  EXPECT_EQ(Hex(reply), "585#117720302e312e30");  // toggle 1, 7 bytes, last: "w 0.1.0"
  EXPECT_EQ(client_.OnFrame(reply, now_, &f).state, Client::State::kDone);
  const auto d = client_.data();
  EXPECT_EQ(std::string(d.begin(), d.end()), "snake-fw 0.1.0");
}

TEST_F(SdoPair, SegmentedDownloadGoldenExchange) {
  const std::vector<uint8_t> data = {'0', '1', '2', '3', '4', '5', '6', '7', '8', '9'};
  CanFrame f;
  ASSERT_TRUE(client_.StartDownload(5, 0x2500, 1, data, now_, &f));
  EXPECT_EQ(Hex(f), "605#210025010a000000");
  CanFrame reply;
  ASSERT_TRUE(server_.OnFrame(f, now_, &reply));
  EXPECT_EQ(Hex(reply), "585#6000250100000000");
  ASSERT_TRUE(client_.OnFrame(reply, now_, &f).send);
  EXPECT_EQ(Hex(f), "605#0030313233343536");  // toggle 0, 7 bytes
  ASSERT_TRUE(server_.OnFrame(f, now_, &reply));
  EXPECT_EQ(Hex(reply), "585#2000000000000000");
  ASSERT_TRUE(client_.OnFrame(reply, now_, &f).send);
  EXPECT_EQ(Hex(f), "605#1937383900000000");  // toggle 1, 3 bytes, last
  ASSERT_TRUE(server_.OnFrame(f, now_, &reply));
  EXPECT_EQ(Hex(reply), "585#3000000000000000");
  EXPECT_EQ(client_.OnFrame(reply, now_, &f).state, Client::State::kDone);
  EXPECT_EQ(store_.GetString(0x2500, 1), "0123456789");
}

TEST_F(SdoPair, EverySizeRoundTrips) {
  std::mt19937 rng(3);
  std::vector<size_t> sizes;
  for (size_t n = 1; n <= 64; ++n) sizes.push_back(n);
  sizes.push_back(kMaxTransferBytes - 1);
  sizes.push_back(kMaxTransferBytes);
  for (size_t n : sizes) {
    std::vector<uint8_t> data(n);
    for (auto& b : data) b = static_cast<uint8_t>(rng());
    Download(0x2500, 1, data);
    ASSERT_EQ(client_.state(), Client::State::kDone) << n;
    EXPECT_EQ(Upload(0x2500, 1), data) << n;
    ASSERT_EQ(client_.state(), Client::State::kDone) << n;
    EXPECT_FALSE(server_.busy());
  }
}

// Transfers run on fixed buffers: once the dictionary exists, nothing is allocated.
TEST_F(SdoPair, TransfersAllocateNothing) {
  const std::vector<uint8_t> data(300, 0x5a);
  CanFrame f;
  testing::LimitMalloc guard;
  ASSERT_TRUE(client_.StartDownload(5, 0x2500, 1, data, now_, &f));
  Run(f);
  ASSERT_TRUE(client_.StartUpload(5, 0x2500, 1, now_, &f));
  Run(f);
  EXPECT_EQ(guard.allocations(), 0);
  EXPECT_EQ(client_.data().size(), 300u);
}

TEST_F(SdoPair, EmptyObjectUploadsAsOneEmptySegment) {
  store_.SetString(0x2500, 1, "");
  EXPECT_TRUE(Upload(0x2500, 1).empty());
  EXPECT_EQ(client_.state(), Client::State::kDone);
}

TEST_F(SdoPair, DictionaryErrorsBecomeAbortCodes) {
  const auto write_abort = [&](uint16_t index, uint8_t sub, std::vector<uint8_t> data) {
    Download(index, sub, data);
    EXPECT_EQ(client_.state(), Client::State::kAborted);
    EXPECT_TRUE(client_.aborted_by_server());
    return client_.abort_code();
  };
  const auto read_abort = [&](uint16_t index, uint8_t sub) {
    Upload(index, sub);
    EXPECT_EQ(client_.state(), Client::State::kAborted);
    return client_.abort_code();
  };
  EXPECT_EQ(write_abort(0x2502, 0, {1, 0, 0, 0}), Abort::kReadOnly);
  EXPECT_EQ(read_abort(0x2503, 0), Abort::kWriteOnly);
  EXPECT_EQ(read_abort(0x3000, 0), Abort::kNoObject);
  EXPECT_EQ(read_abort(0x2500, 9), Abort::kNoSubindex);
  EXPECT_EQ(write_abort(0x2501, 0, {0xe9, 0x03}), Abort::kValueTooHigh);  // 1001 > 1000
  EXPECT_EQ(write_abort(0x2501, 0, {0x01}), Abort::kLengthTooLow);
  EXPECT_EQ(write_abort(0x2501, 0, {1, 2, 3}), Abort::kLengthTooHigh);
  EXPECT_EQ(store_.GetNumber(0x2501, 0), 7);  // nothing of a refused write is applied
  std::vector<uint8_t> big(kMaxTransferBytes, 1);
  big.push_back(2);
  CanFrame f;
  EXPECT_FALSE(client_.StartDownload(5, 0x2500, 1, big, now_, &f));  // refused before sending
}

TEST_F(SdoPair, ServerAbortsAToggleError) {
  const std::vector<uint8_t> data(20, 0xaa);
  CanFrame f;
  ASSERT_TRUE(client_.StartDownload(5, 0x2500, 1, data, now_, &f));
  CanFrame reply;
  ASSERT_TRUE(server_.OnFrame(f, now_, &reply));
  ASSERT_TRUE(client_.OnFrame(reply, now_, &f).send);
  f.data[0] ^= 0x10;  // flip the toggle bit of the first segment
  ASSERT_TRUE(server_.OnFrame(f, now_, &reply));
  EXPECT_EQ(Hex(reply), "585#8000250100000305");  // 0x05030000 toggle bit not alternated
  EXPECT_EQ(client_.OnFrame(reply, now_, &f).state, Client::State::kAborted);
  EXPECT_EQ(client_.abort_code(), Abort::kToggleBit);
}

TEST_F(SdoPair, ClientAbortsAToggleErrorFromTheServer) {
  store_.SetString(0x2500, 1, "0123456789abcdef");
  CanFrame f;
  ASSERT_TRUE(client_.StartUpload(5, 0x2500, 1, now_, &f));
  CanFrame reply;
  ASSERT_TRUE(server_.OnFrame(f, now_, &reply));
  ASSERT_TRUE(client_.OnFrame(reply, now_, &f).send);
  ASSERT_TRUE(server_.OnFrame(f, now_, &reply));
  reply.data[0] ^= 0x10;
  const Client::Step s = client_.OnFrame(reply, now_, &f);
  EXPECT_TRUE(s.send);
  EXPECT_EQ(s.state, Client::State::kAborted);
  EXPECT_EQ(Hex(f), "605#8000250100000305");
  EXPECT_FALSE(client_.aborted_by_server());
}

TEST_F(SdoPair, TimeoutsOnBothSides) {
  CanFrame f;
  ASSERT_TRUE(client_.StartUpload(5, 0x2502, 0, now_, &f));
  EXPECT_FALSE(client_.Poll(now_ + 0.049, &f).send);
  const Client::Step s = client_.Poll(now_ + 0.051, &f);
  EXPECT_TRUE(s.send);
  EXPECT_EQ(s.state, Client::State::kAborted);
  EXPECT_EQ(client_.abort_code(), Abort::kTimeout);
  EXPECT_EQ(Hex(f), "605#8002250000000405");

  // A segmented download that stalls is aborted by the server after its segment timeout.
  const std::vector<uint8_t> data(20, 1);
  ASSERT_TRUE(client_.StartDownload(5, 0x2500, 1, data, now_, &f));
  CanFrame reply;
  ASSERT_TRUE(server_.OnFrame(f, now_, &reply));
  EXPECT_TRUE(server_.busy());
  EXPECT_FALSE(server_.Poll(now_ + 0.5, &reply));
  ASSERT_TRUE(server_.Poll(now_ + 1.0, &reply));
  EXPECT_EQ(Hex(reply), "585#8000250100000405");
  EXPECT_FALSE(server_.busy());
}

TEST_F(SdoPair, BlockTransferAndGarbageGetAborts) {
  CanFrame reply;
  ASSERT_TRUE(server_.OnFrame(ParseCanFrame("605#c018100400000000"), now_, &reply));
  EXPECT_EQ(Hex(reply), "585#8018100401000405");  // 0x05040001 invalid command specifier
  ASSERT_TRUE(server_.OnFrame(ParseCanFrame("605#4018"), now_, &reply));  // short frame
  EXPECT_EQ(Hex(reply), "585#8000000001000405");  // no multiplexer in a 2-byte frame
  // A segment with no transfer in progress.
  ASSERT_TRUE(server_.OnFrame(ParseCanFrame("605#6000000000000000"), now_, &reply));
  EXPECT_EQ(reply.data[0], 0x80);
  // Frames for other nodes are not this server's business.
  EXPECT_FALSE(server_.OnFrame(ParseCanFrame("606#4018100400000000"), now_, &reply));
  EXPECT_EQ(server_.stats().malformed, 2u);
}

TEST_F(SdoPair, OversizeDownloadAnnouncementIsRefused) {
  CanFrame reply;
  // Segmented download announcing 2000 bytes.
  ASSERT_TRUE(server_.OnFrame(ParseCanFrame("605#21002501d0070000"), now_, &reply));
  EXPECT_EQ(Hex(reply), "585#8000250105000405");  // 0x05040005 out of memory
}

TEST_F(SdoPair, ClientIgnoresFramesThatAreNotItsResponse) {
  CanFrame f;
  ASSERT_TRUE(client_.StartUpload(5, 0x2502, 0, now_, &f));
  EXPECT_EQ(client_.OnFrame(ParseCanFrame("586#4302250078563412"), now_, &f).state,
            Client::State::kBusy);  // another node
  EXPECT_EQ(client_.OnFrame(ParseCanFrame("181#0000000000000000"), now_, &f).state,
            Client::State::kBusy);  // not an SDO
  EXPECT_EQ(client_.OnFrame(ParseCanFrame("585#8000300000000206"), now_, &f).state,
            Client::State::kBusy);  // an abort for another object
  EXPECT_FALSE(client_.StartUpload(5, 0x2502, 0, now_, &f));  // busy: one transfer at a time
}

// Random frames into both state machines (seeded): they may abort, never crash or overrun.
TEST_F(SdoPair, RandomFramesNeverBreakTheStateMachines) {
  std::mt19937 rng(11);
  for (int i = 0; i < 20000; ++i) {
    CanFrame f;
    f.can_id = (rng() % 2) ? 0x605 : 0x585;
    f.len = static_cast<uint8_t>(rng() % 9);
    for (auto& b : f.data) b = static_cast<uint8_t>(rng());
    CanFrame out;
    server_.OnFrame(f, now_, &out);
    if (client_.state() != Client::State::kBusy) {
      if (rng() % 2) {
        client_.StartUpload(5, 0x2500, 1, now_, &out);
      } else {
        const std::vector<uint8_t> d(1 + rng() % 40, 7);
        client_.StartDownload(5, 0x2500, 1, d, now_, &out);
      }
    }
    client_.OnFrame(f, now_, &out);
    now_ += 0.01;
    client_.Poll(now_, &out);
    server_.Poll(now_, &out);
  }
  // Both recover: a clean transfer afterwards works.
  client_.Cancel();
  server_.Reset();
  const std::vector<uint8_t> data = {1, 2, 3, 4, 5, 6, 7, 8, 9};
  Download(0x2500, 1, data);
  EXPECT_EQ(client_.state(), Client::State::kDone);
  EXPECT_EQ(Upload(0x2500, 1), data);
}

}  // namespace
}  // namespace snake::protocol::sdo
