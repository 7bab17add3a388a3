// The TCP configuration client against the emulator's TCP server, and its error paths.
#include "snake/drivers/tcp_client.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <gtest/gtest.h>

#include "sim_fixture.h"

namespace snake::drivers {
namespace {

using testing::RunningSim;
using testing::SimSlot;
using testing::SlotScenario;

TEST(TcpConfigClientTest, ReadsInfoAndAppliesSettings) {
  const SimSlot slot{21};
  auto sc = SlotScenario(slot, 3);
  sc.mutable_transports()->mutable_tcp()->set_enabled(true);
  RunningSim sim(sc);
  // The module at the slot's first address (chain position unknown: addresses are shuffled).
  TcpConfigClient client(slot.first_address(), slot.tcp_port());
  ASSERT_FALSE(client.Connect()) << client.peer();
  const snake::v1::Info info = client.ReadInfo();
  int index = -1;
  for (int i = 0; i < 3; ++i) {
    if (sim.emulator().chain().module(i).identity().serial == info.identity().serial()) index = i;
  }
  ASSERT_GE(index, 0);
  EXPECT_EQ(info.identity().ipv4(), slot.first_ipv4());

  snake::v1::MetaMessage set, reply;
  set.mutable_command()->set_command_lifetime_ms(400);
  ASSERT_FALSE(client.Transact(set, &reply));
  EXPECT_FALSE(reply.has_rejection());
  // Settings apply at the module's next 1 ms tick.
  uint32_t lifetime_ms = 0;
  for (int i = 0; i < 100 && lifetime_ms != 400; ++i) {
    usleep(2000);
    lifetime_ms = client.ReadInfo().command_lifetime_ms();
  }
  EXPECT_EQ(lifetime_ms, 400u);

  // A value out of range is refused before it is sent, with the field named.
  snake::v1::MetaMessage bad;
  bad.mutable_command()->mutable_gains()->mutable_torque()->set_kp(-1);
  EXPECT_EQ(client.Transact(bad, &reply), boost::system::errc::invalid_argument);
  EXPECT_NE(client.last_error().find("command.gains.torque.kp = -1"), std::string::npos) << client.last_error();
  EXPECT_TRUE(client.connected());

  // The module refuses what only it can judge: commands while another client holds the lease.
  TcpConfigClient::Options other_options;
  other_options.client_id = 99;
  TcpConfigClient other(slot.first_address(), slot.tcp_port(), other_options);
  snake::v1::MetaMessage move;
  move.mutable_command()->set_position_rad(0.1f);
  move.mutable_command()->set_command_lifetime_ms(5000);
  ASSERT_FALSE(client.Transact(move, &reply));
  ASSERT_FALSE(reply.has_rejection());
  ASSERT_FALSE(other.Transact(move, &reply));
  ASSERT_TRUE(reply.has_rejection());
  EXPECT_EQ(reply.rejection().field(), "header.client_id");
}

TEST(TcpConfigClientTest, RefusedConnectionIsAnErrorCode) {
  // A port nobody listens on: bind one, learn its number, close it.
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  socklen_t len = sizeof a;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  ::close(fd);
  TcpConfigClient client("127.0.0.1", ntohs(a.sin_port));
  EXPECT_EQ(client.Connect(), boost::asio::error::connection_refused);
  EXPECT_FALSE(client.connected());
  EXPECT_THROW(client.ReadInfo(), std::runtime_error);
}

TEST(TcpConfigClientTest, SilentPeerTimesOut) {
  // A listener that accepts (the kernel completes the handshake) but never answers.
  const int fd = ::socket(AF_INET, SOCK_STREAM, 0);
  sockaddr_in a{};
  a.sin_family = AF_INET;
  a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
  ASSERT_EQ(::bind(fd, reinterpret_cast<sockaddr*>(&a), sizeof a), 0);
  ASSERT_EQ(::listen(fd, 4), 0);
  socklen_t len = sizeof a;
  ::getsockname(fd, reinterpret_cast<sockaddr*>(&a), &len);
  TcpConfigClient::Options o;
  o.reply_timeout = std::chrono::milliseconds(50);
  TcpConfigClient client("127.0.0.1", ntohs(a.sin_port), o);
  snake::v1::MetaMessage request, reply;
  request.mutable_request()->set_info(true);
  EXPECT_EQ(client.Transact(request, &reply), boost::asio::error::timed_out);
  EXPECT_FALSE(client.connected());  // the stream is dropped after an error
  try {
    client.ReadInfo();
    FAIL();
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("tcp 127.0.0.1:" + std::to_string(ntohs(a.sin_port)) + ": info request failed"),
              std::string::npos)
        << e.what();
  }
  ::close(fd);
}

}  // namespace
}  // namespace snake::drivers
