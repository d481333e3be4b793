"""The viser dashboard: scene layers, GUI panels, per-session viewers and the websocket proxy.

`VizHub` (started in the app's lifespan) owns one `SessionViewer` per opened session;
`make_router(hub)` adds ``/viser/...`` (client page, websocket proxy, HTML replay export).
`app.viz.draw` holds the pure result -> draw-data functions.
"""
