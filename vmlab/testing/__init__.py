"""vmlab's property tests as a tool for researchers: checks to call from pytest on a radius
schedule, merge kernel or MIS heuristic of your own (vmlab.extend, docs/extending.md). vmlab's own
tests call the same checks on the built-in ones. Each check raises AssertionError with a message
that says what failed and by how much."""
