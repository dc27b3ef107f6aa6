# firmware/firmware.mk - the firmware's build, included by the top-level
# Makefile (paths are relative to the repository root, make's working
# directory). Standalone: make -f firmware/firmware.mk [target].
#
#   firmware            build/cocontour-node, build/servo-replay
#   firmware-test       build and run the unit tests (build/firmware-tests)
#   firmware-asan       the same three under build/asan/, with
#                       -fsanitize=address,undefined
#   firmware-asan-test  run the unit tests of the asan build
#   firmware-clean      remove the firmware's build outputs
#
# Every variable is prefixed FW_ so as not to collide with the includer's.
# FW_EXTRA_CFLAGS is appended to the compiler flags (e.g. -g -O0).

# Keep the includer's default goal (this fragment may be included before
# the includer's first target); standalone, default to `firmware`.
FW_SAVED_DEFAULT_GOAL := $(.DEFAULT_GOAL)
FW_STANDALONE := $(if $(filter 1,$(words $(MAKEFILE_LIST))),yes)

CC ?= cc

FW_WARNINGS := -Wall -Wextra -Werror -pedantic -Wshadow -Wconversion -Wsign-conversion \
               -Wdouble-promotion -Wstrict-prototypes -Wmissing-prototypes -Wpointer-arith \
               -Wcast-qual -Wformat=2 -Wundef -Wvla -Wwrite-strings -Wnull-dereference
FW_CFLAGS := -std=c11 $(FW_WARNINGS) -O2 -g $(FW_EXTRA_CFLAGS)
FW_CPPFLAGS := -Ifirmware/src -MMD -MP
FW_LDLIBS := -lm
FW_ASAN_FLAGS := -fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=all

FW_CORE_SRCS := firmware/src/servo.c firmware/src/proto.c firmware/src/node.c firmware/src/cli.c
FW_PORT_SRCS := firmware/src/port_socketcan.c
FW_NODE_SRCS := $(FW_CORE_SRCS) $(FW_PORT_SRCS) firmware/src/main.c
FW_REPLAY_SRCS := firmware/src/servo.c firmware/src/proto.c firmware/src/node.c \
                  firmware/src/cli.c firmware/tools/servo_replay.c
FW_TEST_SRCS := $(FW_CORE_SRCS) $(FW_PORT_SRCS) $(sort $(wildcard firmware/tests/*.c))
FW_VECTORS := proto/vectors.txt

# $(call fw_objs,TREE,SOURCES): the objects of SOURCES under TREE/obj/
fw_objs = $(patsubst firmware/%.c,$(1)/obj/firmware/%.o,$(2))

FW_BINS := build/cocontour-node build/servo-replay build/firmware-tests
FW_ASAN_BINS := $(addprefix build/asan/,$(notdir $(FW_BINS)))
FW_ALL_SRCS := $(sort $(FW_NODE_SRCS) $(FW_REPLAY_SRCS) $(FW_TEST_SRCS))
FW_DEPS := $(patsubst %.o,%.d,$(call fw_objs,build,$(FW_ALL_SRCS)) \
                               $(call fw_objs,build/asan,$(FW_ALL_SRCS)))

.PHONY: firmware firmware-test firmware-asan firmware-asan-test firmware-clean

firmware: build/cocontour-node build/servo-replay

firmware-test: build/firmware-tests
	build/firmware-tests $(FW_VECTORS)

firmware-asan: $(FW_ASAN_BINS)

firmware-asan-test: build/asan/firmware-tests
	ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1 \
		build/asan/firmware-tests $(FW_VECTORS)

firmware-clean:
	rm -rf build/obj/firmware build/asan/obj/firmware $(FW_BINS) $(FW_ASAN_BINS)

# ---- objects ---------------------------------------------------------------

build/obj/firmware/%.o: firmware/%.c
	@mkdir -p $(@D)
	$(CC) $(FW_CPPFLAGS) $(FW_CFLAGS) -c $< -o $@

build/asan/obj/firmware/%.o: firmware/%.c
	@mkdir -p $(@D)
	$(CC) $(FW_CPPFLAGS) $(FW_CFLAGS) $(FW_ASAN_FLAGS) -c $< -o $@

# ---- binaries --------------------------------------------------------------

build/cocontour-node: $(call fw_objs,build,$(FW_NODE_SRCS))
build/servo-replay: $(call fw_objs,build,$(FW_REPLAY_SRCS))
build/firmware-tests: $(call fw_objs,build,$(FW_TEST_SRCS))
$(FW_BINS):
	@mkdir -p $(@D)
	$(CC) $(FW_CFLAGS) $^ -o $@ $(FW_LDLIBS)

build/asan/cocontour-node: $(call fw_objs,build/asan,$(FW_NODE_SRCS))
build/asan/servo-replay: $(call fw_objs,build/asan,$(FW_REPLAY_SRCS))
build/asan/firmware-tests: $(call fw_objs,build/asan,$(FW_TEST_SRCS))
$(FW_ASAN_BINS):
	@mkdir -p $(@D)
	$(CC) $(FW_CFLAGS) $(FW_ASAN_FLAGS) $^ -o $@ $(FW_LDLIBS)

-include $(FW_DEPS)

ifneq ($(FW_STANDALONE),)
.DEFAULT_GOAL := firmware
else
.DEFAULT_GOAL := $(FW_SAVED_DEFAULT_GOAL)
endif
