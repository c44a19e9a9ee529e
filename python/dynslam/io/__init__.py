"""Files in and out: laser logs (:mod:`~dynslam.io.datasets`), map files one format a module
(:mod:`~dynslam.io.mapfiles`), world files (:mod:`~dynslam.io.worlds`), configuration files
(:mod:`~dynslam.io.config`) and the safe writing of every output (:mod:`~dynslam.io.outputs`).

Nothing here knows about perception, planning or the loops (see ARCHITECTURE.md)."""
