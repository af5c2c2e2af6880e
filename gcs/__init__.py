"""standoff's ground station: mission model, pipeline, daemon, feed and tools."""
