"""The live mission map in the browser: ``standoff-gcs web`` (see :mod:`gcs.web.cli`)."""
