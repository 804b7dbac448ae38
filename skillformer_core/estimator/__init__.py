"""The online estimate: observation windows, the event memory, the skill tracker and the causal estimator.

:mod:`.online` runs the model tick by tick (windows from :mod:`.windows`, events into :mod:`.memory`,
the active skill from :mod:`.tracker`); :mod:`.messages` turns its results into the fields of the
published messages; :mod:`.perturbations` are the robustness study's test-time changes to its inputs.
Training's event selection, the offline tools and the live node all use these modules, so they compute
the same thing.
"""
