"""The `agpf` command line, figures, report and benchmarks (I/O around the `shared` library)."""
