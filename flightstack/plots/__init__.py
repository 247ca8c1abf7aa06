"""``flightstack plot``: the figures a pilot looks at after a flight, drawn from a flight log folder.

Each module holds one kind of figure, as pure functions from a :class:`~flightstack.plots.flight_data.FlightData`
(the log's columns) to a matplotlib :class:`~matplotlib.figure.Figure`, drawn without pyplot so that no GUI
backend is ever touched; :mod:`flightstack.plots.write` saves them as PNGs through Agg.
"""
