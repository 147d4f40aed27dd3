# The simavr harness of the TCL LED board (libsimavr-dev). OUT: build folder (default ../build).
OUT ?= ../build
CFLAGS ?= -O2 -Wall -Wextra
PKGS = simavr simavrparts
SIM_CFLAGS := $(shell pkg-config --cflags $(PKGS) 2>/dev/null || echo -I/usr/include/simavr -I/usr/include/simavr/parts)
SIM_LIBS := -lsimavr -lsimavrparts -lpthread -lutil

$(OUT)/tcl_leds_sim: tcl_leds_sim.c Makefile
	@mkdir -p $(OUT)
	$(CC) $(CFLAGS) $(SIM_CFLAGS) -o $@ $< $(SIM_LIBS)

.PHONY: clean
clean:
	rm -f $(OUT)/tcl_leds_sim
