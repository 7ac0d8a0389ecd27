"""The rig's protocols without ROS: plain classes that take times and messages as arguments
and return decisions (the nodes are their wiring). ``hosts`` the hosts' progress, ``plant``
lockstep and realtime stepping and the end of a run, ``pairing`` the controller's inputs,
``source`` the sources' schedule, ``timing`` timing statistics."""
