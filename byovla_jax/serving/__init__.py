"""Serving a (BYOVLA-wrapped) policy to robots over openpi-client's websocket protocol.

    wire.py         msgpack-numpy codec, observation / control message checks, the keys
    session.py      ServedPolicy (what is served, the metadata), ByovlaSpec (the BYOVLA
                    settings and localizer) and Session (per connection)
    server.py       PolicyServer: websockets, API key, one model worker, error text frames
    batching.py     ModelWorker (the one model thread: gathers concurrent robots' requests,
                    bounded wait and size) and step_batch (one batched policy call for raw
                    sessions; BYOVLA sessions one by one)
    policies.py     build_served: a policy of ``byovla_jax.factory`` by name, optionally in
                    BYOVLA (default localizer: ``localize.client_regions``, the robot's
                    own regions)
    retry.py        the robot's side: resend an observation while the server says its
                    policy is unavailable (bounded backoff, bounded total wait)

The kitchenette as a robot (remote and in-process episode actors) is
``byovla_jax.kitchenette.robot``. Start a server with ``experiments/serve_policy.py``; drive
it with ``experiments/robot_client_kitchenette.py`` or any
``openpi_client.WebsocketClientPolicy``.
"""
