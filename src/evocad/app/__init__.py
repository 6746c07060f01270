"""The application layer: the jobs a user runs, on top of the library.

* :mod:`.pipeline` - design file -> aligned, solved, predicted :class:`~evocad.layout.Layout`
  (``solve_layout``);
* :mod:`.build` - the build and compare jobs (``evocad build``) and their reports;
* :mod:`.simulate_job` - the simulate job (``evocad simulate``, ``evocad build --simulate``);
* :mod:`.outputs` - all-or-nothing output folders and ``write_outputs`` (STEP / 3MF / STL / JSON);
* :mod:`.progress` - the progress display;
* :mod:`.tolerance` - the tolerance job (``evocad tolerance``): Monte-Carlo over print and material
  variation, fold sensitivity;
* :mod:`.cli` - the ``evocad`` command line; :mod:`.demo` - ``evocad demo`` / ``make demo``.

Nothing below this package imports it (``tests/test_architecture.py`` checks).
"""
