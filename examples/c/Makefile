# Build the AGV replay example against the committed generated C.
#   make                 builds build/agv_ftc_replay
#   make BUILD=/tmp/x    builds elsewhere
# The API and the example compile warning-free with the strict flags; the
# CasADi kernels add -Wno-unused-parameter (their uniform signature passes
# iw, w and mem to every kernel, and most kernels use none of them).
GEN ?= ../../generated
BUILD ?= build
CC ?= gcc
CFLAGS = -std=c99 -O2 -Wall -Wextra -pedantic -Werror
KERNEL_CFLAGS = $(CFLAGS) -Wno-unused-parameter

all: $(BUILD)/agv_ftc_replay

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/agv_ftc.o: $(GEN)/agv_ftc.c $(GEN)/agv_ftc.h | $(BUILD)
	$(CC) $(CFLAGS) -I$(GEN) -c $< -o $@

$(BUILD)/agv_ftc_kernels.o: $(GEN)/agv_ftc_kernels.c $(GEN)/agv_ftc_kernels.h | $(BUILD)
	$(CC) $(KERNEL_CFLAGS) -I$(GEN) -c $< -o $@

$(BUILD)/replay.o: replay.c $(GEN)/agv_ftc.h | $(BUILD)
	$(CC) $(CFLAGS) -I$(GEN) -c $< -o $@

$(BUILD)/agv_ftc_replay: $(BUILD)/replay.o $(BUILD)/agv_ftc.o $(BUILD)/agv_ftc_kernels.o
	$(CC) $^ -lm -o $@

clean:
	rm -rf $(BUILD)

.PHONY: all clean
