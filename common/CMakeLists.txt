# snake_common: small shared pieces with no dependency on any other folder.
snake_add_library(NAME common
  SOURCES src/hex.cc
  DEPS Threads::Threads)
