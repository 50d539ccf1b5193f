"""The monitor driven against the simulator: `companion demo` (emulator + live monitor on UDP
loopback) and the in-process closed loop the benchmarks use (sim_driver.py).

A room above both companion/ and sim/, so that the monitor never imports the simulator.
"""
