"""The AGPF-UAV library: world model, grids, A*, potential fields, planners, metrics.

Pure and clock-free: nothing here reads the wall clock, touches the network or
prints (DESIGN.md section 1). Services and the CLI wrap it.
"""
