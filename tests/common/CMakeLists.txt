snake_add_test(NAME hex_test SOURCES hex_test.cc DEPS snake::common)
snake_add_test(NAME bytes_test SOURCES bytes_test.cc DEPS snake::common)
