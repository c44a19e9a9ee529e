"""The autonomy cycle that both drivers (``sim.closed_loop`` and ``live``) run: today its
perception half (:mod:`~dynslam.autonomy.perception`), which feeds the navigator its map."""
