"""The twin in place of the rig, in real time: ``hover-twin serve`` and ``hover-twin drive``.

- :mod:`.packets`: the state and command packets (the rig's I/O: three encoder counts in, four
  motor voltages out, every control period).
- :mod:`.server`: one run paced by the wall clock, stepped one period at a time through the
  run's compiled core (:class:`~hover_twin.stepping.lanes.Lanes`, as the Gymnasium environment), its
  I/O over UDP.
- :mod:`.outputs`: the run's CSV and Rerun outputs, written by a child process the paced loop
  hands its rows to.
- :mod:`.stats`: counts and timing figures.
- :mod:`.client`: the client (:mod:`hover_twin.realtime.hil` for users) and the compiled controllers as clients.
"""
