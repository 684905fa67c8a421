"""tests/prerequisites.py: the capabilities read from /proc, not taken from being root."""
from prerequisites import (CAP_NET_ADMIN, CAP_SYS_ADMIN, CAP_SYS_NICE, effective_capabilities,
                           has_capability)

# root in a default Docker container: no CAP_SYS_ADMIN (21), CAP_NET_ADMIN (12) or
# CAP_SYS_NICE (23); the bounding set as docker's defaults leave it
DOCKER_ROOT = "Name:\tpython\nCapInh:\t0000000000000000\nCapPrm:\t00000000a80425fb\n" \
              "CapEff:\t00000000a80425fb\nCapBnd:\t00000000a80425fb\n"
PRIVILEGED = "CapEff:\t000001ffffffffff\n"


def test_capabilities_come_from_the_effective_set():
    assert effective_capabilities(DOCKER_ROOT) == 0xa80425fb
    for cap in (CAP_NET_ADMIN, CAP_SYS_ADMIN, CAP_SYS_NICE):
        assert not has_capability(cap, DOCKER_ROOT)
        assert has_capability(cap, PRIVILEGED)
    assert has_capability(0, DOCKER_ROOT)          # CAP_CHOWN: docker leaves it
    assert effective_capabilities("Name:\tx\n") == 0
