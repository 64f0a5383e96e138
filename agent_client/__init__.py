"""The per-robot agent process: one TCP connection, one Nao, the walk engine every 20 ms cycle.

- :mod:`agent_client.connection`: the socket and :mod:`simwire` framing;
- :mod:`agent_client.perception`: one tolerant parser of everything a server sends;
- :mod:`agent_client.effectors`: the text of scene/init/beam/joint/syn messages;
- :mod:`agent_client.agent`: :class:`~agent_client.agent.NaoAgent`, handshake and per-cycle loop;
- :mod:`agent_client.launcher`: ``--count N`` agents as separate processes;
- :mod:`agent_client.position`: the walk test's ``PositionSource`` seam (ground truth or estimate);
- :mod:`agent_client.local_server`: a server subprocess on free ports for the walk test and tests;
- :mod:`agent_client.walk_test`: the 15 m straight-walk test (the paper's Table 2).

Run ``python -m agent_client --help`` (also ``gaitforge-agent``) and
``python -m agent_client.walk_test --help``.
"""
