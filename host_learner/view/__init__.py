"""The view (`g2p view`, the experiments' `--view`): a page served on 127.0.0.1 that draws
the leg, its angles, activations, belt travel and power from the daemon's telemetry or
from a recorded run, beside the session's attempt table and reward.

    session_data   what the page shows of a session folder (JSON-ready)
    feed           the telemetry stream, one thread, fanned out to every open page
    server         the HTTP server: the page, /config, /events, /session, /run
    live           --view: the server started beside an experiment
    static/        the page: index.html, view.js, view.css
"""
