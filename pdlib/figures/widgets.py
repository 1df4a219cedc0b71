"""Notebook widgets that also run unattended (nbmake, CI).

:func:`interact_view` is ``ipywidgets.interact`` with one difference. ``interact`` draws its
first view by running the function inside an ``Output`` widget while the cell executes; under
nbclient (which nbmake runs) the cell's final "idle" message is then not seen and the cell
waits out its whole timeout (measured here: exactly 300 s for a one-slider notebook, ipywidgets
8.1.9, nbclient 0.11; a plain cell takes under a second). ``interact_view`` instead runs the
first call under IPython's ``capture_output`` and puts the captured outputs into the ``Output``
widget's state directly; later slider moves redraw inside the widget as usual.
"""

from __future__ import annotations


def interact_view(fn, **controls) -> None:
    """Sliders (or other widgets) for ``fn``'s keyword arguments and a view that follows them.

    ``controls``: ``name=widget`` or an ``interact`` abbreviation (``(lo, hi)``, ``(lo, hi, step)``,
    a list of options, a bool). Displays a ``VBox`` of the controls and the view.
    """
    import ipywidgets as w
    from IPython.display import clear_output, display
    from IPython.utils.capture import capture_output

    ws = {}
    for name, c in controls.items():
        ws[name] = c if isinstance(c, w.Widget) else w.interactive.widget_from_abbrev(c)
        if ws[name] is None:
            raise ValueError(f"cannot make a widget for {name}={c!r}")
        ws[name].description = name
    out = w.Output()

    def values():
        return {k: v.value for k, v in ws.items()}

    # the first view: captured, then stored in the widget (no Output capture while executing)
    with capture_output() as cap:
        fn(**values())
    out.outputs = tuple({"output_type": "display_data", "data": o.data, "metadata": o.metadata} for o in cap.outputs) + (
        ({"output_type": "stream", "name": "stdout", "text": cap.stdout},) if cap.stdout else ()
    )

    def redraw(_change=None):
        with out:
            clear_output(wait=True)
            fn(**values())

    for v in ws.values():
        v.observe(redraw, names="value")
    box = w.VBox([*ws.values(), out])
    display(box)
