"""Serving a (BYOVLA-wrapped) policy to robots over openpi-client's websocket protocol.

    protocol.py     msgpack-numpy codec, observation / control message checks, the keys
    session.py      ServedPolicy (what is served, the metadata) and Session (per connection)
    server.py       PolicyServer: websockets, API key, one model worker, error text frames
    policies.py     policies by name (kitchenette, octo, openvla, analytic) and BYOVLA specs
                    (default localizer: ``localize.client_regions``, the robot's own regions)
    kitchenette.py  the kitchenette as a robot; remote and in-process episode actors

Start a server with ``experiments/serve_policy.py``; drive it with
``experiments/robot_client_kitchenette.py`` or any ``openpi_client.WebsocketClientPolicy``.
"""
