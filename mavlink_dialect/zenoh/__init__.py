"""MAVLink over Zenoh: the key scheme, the session options, the session node and the link.

Key scheme (``docs/zenoh.md``), every payload raw MAVLink frames of our dialect:

    <prefix>/<sysid>/<compid>/<MESSAGE_NAME>   one MAVLink 2 frame, published by the vehicle
                                               (e.g. ``fleet/3/1/ATTITUDE_QUATERNION``)
    <prefix>/<sysid>/in                        frames for vehicle <sysid> (one or several whole
                                               frames per sample), handled as from a UDP GCS

so that ``fleet/*/1/ATTITUDE_QUATERNION`` is the attitude of the whole fleet and
``fleet/3/**`` everything of vehicle 3.  The default prefix is ``fleet``.

Modules: :mod:`~mavlink_dialect.zenoh.keys` (the key scheme),
:mod:`~mavlink_dialect.zenoh.options` (``ZenohOptions``: mode, endpoints, configuration
file; the ``--zenoh-*`` options), :mod:`~mavlink_dialect.zenoh.node` (``ZenohNode``: one
session used from asyncio, owned and closed by it), :mod:`~mavlink_dialect.zenoh.link`
(``ZenohLink``: a MAVLink link over a node).

Nothing is imported here, so that ``mavlink_dialect.zenoh.keys`` does not load Zenoh.
Every module imports the third-party ``zenoh`` by its absolute name (this package never
shadows it: imports are absolute).
"""
