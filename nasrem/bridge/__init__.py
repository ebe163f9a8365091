"""The Zenoh bridge: a run's records, inspection and commands for other machines (:mod:`nasrem.bridge.server`),
the client over the network (:mod:`nasrem.bridge.remote`), their payloads (:mod:`nasrem.bridge.payload`)
and who may command (:mod:`nasrem.bridge.settings`). Importing this package imports no Zenoh."""
