"""``tsmc bench``: benchmarks, each printed beside a ceiling measured in the same run.

One module per item of the main table (``tsmc bench``), in table order: ``lockstep`` (1, with
its ceiling ``pingpong``), ``composed`` (2), ``inprocess`` (3), ``realtime`` (4, with its
ceiling ``bare_loop``), ``recorder`` (5), ``compute`` (6), ``metrics`` (7), ``memory`` (8); and
the items with their own arguments and report section: ``fastrun`` (index-only runs) and
``campaign`` (the campaign engine). Shared: ``common`` (configuration, child processes),
``driver`` (the instrumented sim_driver), ``stats``, ``report``, ``suite`` (runs the items of
the table in order) and ``cli`` (``main``).
"""
