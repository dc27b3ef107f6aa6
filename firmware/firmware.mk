# firmware/firmware.mk - the firmware's build, included by the top-level
# Makefile (paths are relative to the repository root, make's working
# directory). Standalone: make -f firmware/firmware.mk [target].
#
#   firmware            build/cocontour-node, build/servo-replay
#   firmware-test       build and run the unit tests (build/firmware-tests)
#   firmware-asan       the same three under build/asan/, with
#                       -fsanitize=address,undefined
#   firmware-asan-test  run the unit tests of the asan build, then replay the
#                       fuzz seeds and regression inputs through the fuzz
#                       harness's invariants (no clang needed)
#   firmware-clean      remove the firmware's build outputs (not the fuzz corpus)
#   fuzz                libFuzzer on the node (clang): FUZZ_SECONDS (default 60)
#                       or FUZZ_RUNS executions, corpus build/fuzz-corpus seeded
#                       by firmware/fuzz/make_seeds.c, crashes in build/fuzz/artifacts
#   fuzz-smoke          the same for CI: 20000 executions or 20 s, fresh corpus
#   firmware-format-check  clang-format --dry-run --Werror over the firmware's
#                       sources (.clang-format at the root; FW_CLANG_FORMAT,
#                       default clang-format, pinned in requirements-dev.txt)
#   firmware-format     format them in place with the same clang-format
#
# Every variable is prefixed FW_ so as not to collide with the includer's,
# except the fuzz knobs FUZZ_SECONDS and FUZZ_RUNS.
# FW_EXTRA_CFLAGS is appended to the compiler flags (e.g. -g -O0).
# The fuzz targets need clang with libFuzzer (FW_FUZZ_CC, default clang);
# firmware/fuzz/ensure-clang installs it on Debian as root, else says how.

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

# The pure node: no sockets, no clock, no printing (bench/firmware.py builds
# the same set: firmware/src/*.c but main.c, cli.c and the port).
FW_PURE_SRCS := $(addprefix firmware/src/,servo.c proto.c cia402.c drive.c limit.c od.c node_od.c node.c \
                                           node_cycle.c node_rx.c)
FW_CORE_SRCS := $(FW_PURE_SRCS) firmware/src/cli.c
FW_PORT_SRCS := firmware/src/port_socketcan.c
FW_NODE_SRCS := $(FW_CORE_SRCS) $(FW_PORT_SRCS) firmware/src/main.c
FW_REPLAY_SRCS := $(FW_CORE_SRCS) firmware/tools/servo_replay.c
FW_TEST_SRCS := $(FW_CORE_SRCS) $(FW_PORT_SRCS) $(sort $(wildcard firmware/tests/*.c))
FW_VECTORS := proto/vectors.txt
FW_HARNESS_SRCS := $(FW_PURE_SRCS) firmware/fuzz/fuzz_node.c
FW_REPLAY_MAIN := firmware/fuzz/replay_main.c
FW_SEEDS_SRCS := firmware/fuzz/make_seeds.c
FW_FORMAT_SRCS := $(sort $(wildcard firmware/src/*.[ch] firmware/tests/*.[ch] firmware/fuzz/*.[ch] \
                                    firmware/tools/*.[ch]))
FW_CLANG_FORMAT ?= clang-format

# $(call fw_objs,TREE,SOURCES): the objects of SOURCES under TREE/obj/
fw_objs = $(patsubst firmware/%.c,$(1)/obj/firmware/%.o,$(2))

FW_BINS := build/cocontour-node build/servo-replay build/firmware-tests
FW_ASAN_BINS := $(addprefix build/asan/,$(notdir $(FW_BINS))) build/asan/fuzz-replay
FW_ALL_SRCS := $(sort $(FW_NODE_SRCS) $(FW_REPLAY_SRCS) $(FW_TEST_SRCS) $(FW_HARNESS_SRCS) \
                      $(FW_REPLAY_MAIN) $(FW_SEEDS_SRCS))

# fuzzing
FUZZ_SECONDS ?= 60
FUZZ_RUNS ?=
FW_FUZZ_CC ?= clang
FW_FUZZ_FLAGS := -fsanitize=fuzzer,address,undefined -fno-omit-frame-pointer \
                 -fno-sanitize-recover=all
FW_FUZZ_BIN := build/fuzz/fuzz-node
FW_FUZZ_CORPUS := build/fuzz-corpus
FW_FUZZ_SEEDS := build/fuzz/seeds
FW_FUZZ_REGRESSIONS := firmware/fuzz/regressions
FW_FUZZ_OPTS := -artifact_prefix=build/fuzz/artifacts/ -max_len=2048 -timeout=10 \
                -print_final_stats=1 -use_value_profile=1
FW_DEPS := $(patsubst %.o,%.d,$(call fw_objs,build,$(FW_ALL_SRCS)) \
                               $(call fw_objs,build/asan,$(FW_ALL_SRCS)))

.PHONY: firmware firmware-test firmware-asan firmware-asan-test firmware-clean fuzz fuzz-smoke \
        fw-fuzz-seeds firmware-format-check firmware-format

firmware: build/cocontour-node build/servo-replay

firmware-test: build/firmware-tests
	build/firmware-tests $(FW_VECTORS)

firmware-asan: $(FW_ASAN_BINS)

firmware-asan-test: build/asan/firmware-tests build/asan/fuzz-replay fw-fuzz-seeds
	ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1 \
		build/asan/firmware-tests $(FW_VECTORS)
	ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1 \
		build/asan/fuzz-replay $(FW_FUZZ_SEEDS) $(FW_FUZZ_REGRESSIONS)

# The version first: another clang-format may format differently.
firmware-format-check:
	@$(FW_CLANG_FORMAT) --version
	$(FW_CLANG_FORMAT) --dry-run --Werror $(FW_FORMAT_SRCS)

firmware-format:
	@$(FW_CLANG_FORMAT) --version
	$(FW_CLANG_FORMAT) -i $(FW_FORMAT_SRCS)

firmware-clean:
	rm -rf build/obj/firmware build/asan/obj/firmware $(FW_BINS) $(FW_ASAN_BINS) build/fuzz

# ---- fuzzing ---------------------------------------------------------------

fw-fuzz-seeds: build/fuzz/make-seeds
	@mkdir -p $(FW_FUZZ_SEEDS)
	build/fuzz/make-seeds $(FW_FUZZ_SEEDS)

fuzz: $(FW_FUZZ_BIN) fw-fuzz-seeds
	@mkdir -p $(FW_FUZZ_CORPUS) build/fuzz/artifacts
	cp $(FW_FUZZ_SEEDS)/* $(FW_FUZZ_CORPUS)/
	$(FW_FUZZ_BIN) $(FW_FUZZ_OPTS) \
		$(if $(FUZZ_RUNS),-runs=$(FUZZ_RUNS),-max_total_time=$(FUZZ_SECONDS)) \
		$(FW_FUZZ_CORPUS) $(FW_FUZZ_REGRESSIONS)

fuzz-smoke: $(FW_FUZZ_BIN) fw-fuzz-seeds
	rm -rf build/fuzz/smoke-corpus
	@mkdir -p build/fuzz/smoke-corpus build/fuzz/artifacts
	cp $(FW_FUZZ_SEEDS)/* build/fuzz/smoke-corpus/
	$(FW_FUZZ_BIN) $(FW_FUZZ_OPTS) -seed=1 -runs=20000 -max_total_time=20 \
		build/fuzz/smoke-corpus $(FW_FUZZ_REGRESSIONS)

# One clang command (no objects): the harness and the pure node modules,
# instrumented for coverage and sanitized.
$(FW_FUZZ_BIN): $(FW_HARNESS_SRCS) $(wildcard firmware/src/*.h firmware/fuzz/*.h)
	@firmware/fuzz/ensure-clang $(FW_FUZZ_CC)
	@mkdir -p $(@D)
	$(FW_FUZZ_CC) -Ifirmware/src $(FW_CFLAGS) $(FW_FUZZ_FLAGS) $(FW_HARNESS_SRCS) -o $@ $(FW_LDLIBS)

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
build/fuzz/make-seeds: $(call fw_objs,build,$(FW_SEEDS_SRCS))
$(FW_BINS) build/fuzz/make-seeds:
	@mkdir -p $(@D)
	$(CC) $(FW_CFLAGS) $^ -o $@ $(FW_LDLIBS)

build/asan/cocontour-node: $(call fw_objs,build/asan,$(FW_NODE_SRCS))
build/asan/servo-replay: $(call fw_objs,build/asan,$(FW_REPLAY_SRCS))
build/asan/firmware-tests: $(call fw_objs,build/asan,$(FW_TEST_SRCS))
build/asan/fuzz-replay: $(call fw_objs,build/asan,$(FW_HARNESS_SRCS) $(FW_REPLAY_MAIN))
$(FW_ASAN_BINS):
	@mkdir -p $(@D)
	$(CC) $(FW_CFLAGS) $(FW_ASAN_FLAGS) $^ -o $@ $(FW_LDLIBS)

-include $(FW_DEPS)

ifneq ($(FW_STANDALONE),)
.DEFAULT_GOAL := firmware
else
.DEFAULT_GOAL := $(FW_SAVED_DEFAULT_GOAL)
endif
