"""Global planner service (issue 4 adds the Zenoh shell).

Its core is `shared.planners.plan`: AGPF on the known map, chosen by name.
"""
