# Build and run a C program against the C code generated from an exported model.
#
#   make                      # generate build/moderl_model.c from models/paper_full, compile
#   make run                  # ... and run it at the default point
#   make MODEL=path/to/export OUT=/tmp/cbuild PYTHON=.venv/bin/python
#
# Needs gcc and a Python with casadi (for generate.py only; the program itself needs neither).
MODEL ?= ../../models/paper_full
OUT ?= build
PYTHON ?= python3
CC ?= gcc
CFLAGS ?= -O1

all: $(OUT)/c_client

$(OUT)/moderl_model.c: $(MODEL)/model.json generate.py
	$(PYTHON) generate.py $(MODEL) $(OUT)

$(OUT)/c_client: main.c $(OUT)/moderl_model.c
	$(CC) $(CFLAGS) -I$(OUT) main.c $(OUT)/moderl_model.c -o $@ -lm

run: $(OUT)/c_client
	$(OUT)/c_client

clean:
	rm -rf $(OUT)

.PHONY: all run clean
