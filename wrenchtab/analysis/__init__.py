"""Tools that judge and plan tables through the runtime: ``verify`` (a table against the model it
was built from) and ``planner`` (the grid that meets an error target in the least memory)."""
