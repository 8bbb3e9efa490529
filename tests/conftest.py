"""Test-suite set-up: choose the headless GL backend before anything imports mujoco."""

from sim import gl

gl.configure()
