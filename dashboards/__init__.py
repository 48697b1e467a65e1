"""Live monitoring in Rerun: the bridge from the Zenoh streams (``bridge``), the entity
logging functions (``entities``), the blueprint (``blueprint``), the viewer service
(``service``) and MCAP -> .rrd (``to_rrd``)."""
