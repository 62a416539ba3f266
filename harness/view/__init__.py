"""See a catch: a live or offline 3-D view of the cell in Rerun (``catchlab view``).

``scene`` turns protocol messages into Rerun log calls (the one code path), over the static cell
that ``cell`` draws (ground, catch plane, arm, cameras); ``live`` streams a running world into it,
``offline`` a recording; ``trajectory`` is the path math; ``output`` starts the viewers and sends
the view to them or to a file, with the layout of ``blueprint``; ``settings`` holds the typed
settings, ``cli`` the command-line options. See docs/view.md.
"""
