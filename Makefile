# ftquad build plumbing.
#
# The venv route (make demo / test / bench / lint) installs the three packages editable with pip:
# enough for in-process tests and the command-line tools, but NOT for `ros2 run`, because pip
# ignores setup.cfg [install] and copies no data_files. For `ros2 run`, build with colcon
# (`make colcon`, or see docs/ros_users.md).

VENV ?= .venv
PY = $(VENV)/bin/python
# Interpreter used only to create the venv.
PYTHON3 ?= python3

PKGS = ftquad_msgs_py ftquad_sim ftquad_control
COLCON_DIR = runs/colcon
# Extra colcon build arguments, e.g. make colcon COLCON_ARGS=--symlink-install
COLCON_ARGS ?=

# Keep DDS discovery on loopback for every recipe. Each run can get its own domain:
# ROS_DOMAIN_ID=17 make test (0..101 is safe for Fast DDS on Linux).
export ROS_AUTOMATIC_DISCOVERY_RANGE = LOCALHOST
ROS_DOMAIN_ID ?= 42
export ROS_DOMAIN_ID
# rclpy.init needs HOME or ROS_LOG_DIR; keep ROS logs with the other run artifacts.
ROS_LOG_DIR ?= $(CURDIR)/runs/ros_logs
export ROS_LOG_DIR

INSTALLED = $(VENV)/.installed
COLCON_INSTALLED = $(VENV)/.colcon-installed

.PHONY: install demo test bench lint colcon clean distclean

install: $(INSTALLED)

# Re-run when the pins, a setup.py or this Makefile change.
$(INSTALLED): Makefile requirements.txt $(addsuffix /setup.py,$(PKGS))
	test -x $(PY) || $(PYTHON3) -m venv $(VENV)
	$(PY) -m pip install -q --upgrade pip
	$(PY) -m pip install -q -r requirements.txt
	$(PY) -m pip install -q $(foreach p,$(PKGS),-e ./$(p))
	@# setuptools' editable finder runs after the normal path search, so from the repo root (where
	@# `python -m` and pytest put the cwd on sys.path) the outer folder ftquad_sim/ would be
	@# imported as an empty namespace package instead of ftquad_sim/ftquad_sim/; and it only maps
	@# packages that existed at install time. Putting the package roots on sys.path as well makes
	@# the real packages win from any cwd, whenever they were created.
	printf '%s\n' $(abspath $(PKGS)) > "$$($(PY) -c 'import sysconfig; print(sysconfig.get_path("purelib"))')/ftquad_src.pth"
	@# Compile the numba kernels once (about a minute), so nodes and tests start at once.
	$(PY) -m ftquad_control.compiled
	touch $@

demo: $(INSTALLED)
	@mkdir -p $(ROS_LOG_DIR)
	$(PY) -m ftquad_control.tools.demo

# colcon too, so test_ros_colcon_layout.py builds the packages the way a ROS user does (it skips without it).
test: $(INSTALLED) $(COLCON_INSTALLED)
	@mkdir -p $(ROS_LOG_DIR)
	$(PY) -m pytest -q test

bench: $(INSTALLED)
	@mkdir -p $(ROS_LOG_DIR)
	for f in bench/bench_*.py; do \
		[ -e "$$f" ] || continue; \
		echo "== $$f"; \
		$(PY) "$$f" || exit 1; \
	done

lint: $(INSTALLED)
	$(VENV)/bin/ruff check .

$(COLCON_INSTALLED): requirements-colcon.txt $(INSTALLED)
	$(PY) -m pip install -q -r requirements-colcon.txt
	touch $@

# colcon from the venv, so the installed executables' shebang is the venv's python.
colcon: $(COLCON_INSTALLED)
	$(VENV)/bin/colcon --log-base $(COLCON_DIR)/log build \
		--base-paths $(PKGS) \
		--build-base $(COLCON_DIR)/build \
		--install-base $(COLCON_DIR)/install $(COLCON_ARGS)

clean:
	rm -rf runs build install log

distclean: clean
	rm -rf $(VENV)
