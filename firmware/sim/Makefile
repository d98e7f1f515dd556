# The simavr harness (Debian simavr, libsimavr-dev, libelf-dev) and the firmware it runs.
OUT ?= .
$(OUT)/dmr_avr_harness: harness.c
	$(CC) -O2 -Wall -Wextra -I/usr/include/simavr harness.c -o $@ -lsimavrparts -lsimavr -lelf -lpthread -lutil
