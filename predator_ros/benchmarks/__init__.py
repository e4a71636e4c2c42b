"""The code behind the benchmark commands: each module measures one thing and writes its section of
docs/BENCHMARKS.md with the command and the machine."""
