"""The twin stepped one control period at a time from outside: the layer the Gymnasium environments
(:mod:`hover_twin.env`) and the real-time server (:mod:`hover_twin.realtime`) both stand on, with no
gymnasium and no sockets in it.

- :mod:`.period`: a period of a lane in compiled code (the agent's or the client's command written
  into the external controller, then the core's own ``run_periods``), and the packed workspace;
- :mod:`.observation`: what the next period's controller will see, and the reward;
- :mod:`.lanes`: N runs stepped this way, their resets, and how an episode becomes a run.
"""
