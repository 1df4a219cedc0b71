"""Stage 7, figures and notebook helpers: the one figure registry ``pdlib reproduce`` and the
notebooks call (:mod:`.reproduce`), plotting (:mod:`.plots`, :mod:`.dm_figures`,
:mod:`.metrics_figures`) and widgets (:mod:`.widgets`). Nothing below imports it."""
