# tessera — the two commands in the README are `make demo` and `make test`.
# Both install missing Debian packages (scripts/install-deps.sh), configure and build.
BUILD ?= build
JOBS ?= $(shell nproc)
DEMO_OUT ?= $(BUILD)/demo
CMAKE_FLAGS ?=

.PHONY: demo test test-sanitize bench build deps fuzz clean

deps:
	@scripts/install-deps.sh
	@scripts/install-viewer-deps.sh

build: deps
	@cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release $(CMAKE_FLAGS) >/dev/null
	@cmake --build $(BUILD) -j $(JOBS)

demo: build
	@scripts/demo.sh $(BUILD)/bin/tessera $(DEMO_OUT)

test: build
	@cd $(BUILD) && ctest --output-on-failure -j $(JOBS) --timeout 600

test-sanitize: deps
	@cmake -S . -B $(BUILD)-sanitize -DCMAKE_BUILD_TYPE=Debug -DTESSERA_SANITIZE=ON -DTESSERA_BUILD_BENCH=OFF >/dev/null
	@cmake --build $(BUILD)-sanitize -j $(JOBS)
	@# The 100k-point shapes take tens of minutes under ASan; their code paths run at 5k/20k.
	@cd $(BUILD)-sanitize && ctest --output-on-failure -j $(JOBS) --timeout 1800 -E BlueNoise100k

bench:
	@scripts/install-deps.sh --bench
	@cmake -S . -B $(BUILD) -DCMAKE_BUILD_TYPE=Release $(CMAKE_FLAGS) >/dev/null
	@cmake --build $(BUILD) -j $(JOBS)
	@scripts/bench.sh $(BUILD)/bin

fuzz:
	@scripts/install-deps.sh --fuzz
	@CXX=clang++ cmake -S . -B $(BUILD)-fuzz -DCMAKE_BUILD_TYPE=RelWithDebInfo -DTESSERA_FUZZ=ON \
	  -DTESSERA_BUILD_TESTS=OFF -DTESSERA_BUILD_BENCH=OFF -DTESSERA_BUILD_APPS=OFF >/dev/null
	@cmake --build $(BUILD)-fuzz -j $(JOBS)
	@echo "fuzzers in $(BUILD)-fuzz/fuzz; run e.g. mkdir -p /tmp/corpus-ply && $(BUILD)-fuzz/fuzz/fuzz_ply /tmp/corpus-ply fuzz/corpus/ply -max_total_time=600 -rss_limit_mb=2048 -timeout=10"

clean:
	rm -rf $(BUILD) $(BUILD)-sanitize $(BUILD)-fuzz
