"""The execution layer: pieces of work with needs run in the driver, on local workers or
as Ray tasks (``executor``), and the connection to a Ray cluster (``cluster``)."""
