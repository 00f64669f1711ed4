"""Performance figures of the planner, its smoothing and the service's transports (`hopeplan
bench`, `make bench`). They print figures; nothing here is a test. Not part of the package."""
