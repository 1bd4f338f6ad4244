"""The five services of DESIGN.md section 1: pure cores and thin I/O shells."""
