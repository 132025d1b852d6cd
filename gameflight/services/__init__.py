"""One library function per command, each returning a frozen result object.

:mod:`gameflight.services.plan` (:func:`~gameflight.services.plan.plan_mission`),
:mod:`gameflight.services.sitl` (:func:`~gameflight.services.sitl.fly_sitl`) and
:mod:`gameflight.services.sweep` (:func:`~gameflight.services.sweep.sweep_mission`).
Nothing here prints: progress goes through callbacks the caller gives
(``on_progress(done, total)``), and the CLI (:mod:`gameflight.cli`) draws the results.
Bad options raise :class:`~gameflight.errors.InputError` naming the option.
"""
