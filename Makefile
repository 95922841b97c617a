# hydro-servo: the two front-door commands are `make demo` and `make test`.
# Every ROS process started from here keeps its DDS traffic on this host.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
ROS_DOMAIN_ID ?= 42
export ROS_DOMAIN_ID
HYDRO := .venv/bin/hydro
PYTEST_ARGS ?=
REPORT ?= reports/compare

.PHONY: bootstrap demo test bench colcon clean

bootstrap:
	@scripts/bootstrap

demo: bootstrap
	$(HYDRO) experiment compare --out $(REPORT)

test: bootstrap
	@scripts/test $(PYTEST_ARGS)

bench: bootstrap
	$(HYDRO) bench

colcon: bootstrap
	.venv/bin/colcon build --base-paths src

clean:
	rm -rf build install log reports .pytest_cache
