"""The swarm model and its sliding-mode controller (numpy only).

============================  =====================================================
:mod:`.params`                :class:`SwarmParams`, :class:`ControllerGains`
:mod:`.model`                 :class:`SwarmModel`: dynamics (1)-(4), outputs (5)-(8), B (30), drift
:mod:`.references`            desired center, T and J with their derivatives
:mod:`.sliding`               :class:`SlidingController`: the sliding laws (19)-(27)
:mod:`.simulation`            the point-mass closed loop (model + controller + allocation)
============================  =====================================================
"""
