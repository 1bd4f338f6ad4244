"""Local planner service: AGPF local planning, AGPF.md section 3 (issue 3; not built yet)."""
