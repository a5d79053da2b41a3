# Build and run the wrenchtab C decoupler demo: `make` (or `make run`).
CC ?= cc
CFLAGS ?= -std=c99 -O3 -Wall -Wextra   # add -march=<your CPU> for its vector units
LDLIBS = -lm

run: example
	./example wrenchtab_table.bin

example: example.c wrenchtab.c wrenchtab.h wt_status.h wt_layout.h
	$(CC) $(CFLAGS) -o $@ example.c wrenchtab.c $(LDLIBS)

# the table compiled in (needs `wrenchtab export --embed`)
embedded: example.c wrenchtab.c wrenchtab.h wt_status.h wt_layout.h wrenchtab_table_data.h
	$(CC) $(CFLAGS) -DWT_EMBED -o example_embedded example.c wrenchtab.c $(LDLIBS)
	./example_embedded

# the single-precision build: float arithmetic for a single-precision FPU (needs a float32 table:
# `wrenchtab export --dtype float32`)
single: example.c wrenchtab.c wrenchtab.h wt_status.h wt_layout.h
	$(CC) $(CFLAGS) -DWT_SINGLE -o example_single example.c wrenchtab.c $(LDLIBS)
	./example_single wrenchtab_table.bin

clean:
	rm -f example example_embedded example_single

.PHONY: run clean embedded single
