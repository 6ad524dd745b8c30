# ${prefix}: ${description}. `make` builds the standalone driver and a shared library.
CC ?= cc
CFLAGS ?= -std=c99 -O2

all: ${prefix}_driver lib${prefix}.so

${prefix}_driver: ${prefix}_driver.c ${prefix}.c ${prefix}_eval.c ${prefix}.h ${prefix}_eval.h
	$$(CC) $$(CFLAGS) -o $$@ ${prefix}_driver.c ${prefix}.c ${prefix}_eval.c -lm

lib${prefix}.so: ${prefix}.c ${prefix}_eval.c ${prefix}.h ${prefix}_eval.h
	$$(CC) $$(CFLAGS) -fPIC -shared -o $$@ ${prefix}.c ${prefix}_eval.c -lm

clean:
	rm -f ${prefix}_driver lib${prefix}.so
