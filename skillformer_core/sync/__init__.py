"""The sensor streams before the model: synchronization into ticks, their stamps, health and rates.

:mod:`.policy` is the set-forming policy (ApproximateTime or the minimal-spread variant) on stamps alone;
:mod:`.live` feeds it message by message as a node receives them (clock resets, counts); :mod:`.stamps`
decides per stream whether header stamps or arrival times are used; :mod:`.monitor` judges each stream's
health (rate, staleness, frames lost before the node); :mod:`.rates` handles input that ticks at another
rate than the model was trained at. The exporter, the bag tools and both nodes use these modules only.
"""
