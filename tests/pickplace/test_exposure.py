"""Nothing the station opens is reachable from another machine: Meshcat on 127.0.0.1, no LCM multicast."""
import os
import re

from pydrake.lcm import DrakeLcm

from pickplace.station import local_meshcat, make_station


def _own_sockets(kind: str) -> list[str]:
    """Local addresses (hex ip:port as /proc/net prints them) of this process's sockets of ``kind`` (tcp/udp)."""
    inodes = set()
    for fd in os.listdir("/proc/self/fd"):
        try:
            found = re.match(r"socket:\[(\d+)\]", os.readlink(f"/proc/self/fd/{fd}"))
        except OSError:
            continue
        if found:
            inodes.add(found.group(1))
    addresses = []
    for table in (f"/proc/net/{kind}", f"/proc/net/{kind}6"):
        if os.path.exists(table):
            with open(table) as f:
                for line in f.read().splitlines()[1:]:
                    fields = line.split()
                    if fields[9] in inodes:
                        addresses.append(fields[1])
    return addresses


def test_meshcat_listens_on_localhost_only():
    before = set(_own_sockets("tcp"))
    meshcat = local_meshcat()
    port = int(meshcat.port())
    opened = [a for a in _own_sockets("tcp") if a not in before and int(a.split(":")[1], 16) == port]
    assert opened, f"no listening socket found for port {port}"
    assert all(a.split(":")[0] in ("0100007F", "00000000000000000000000001000000") for a in opened), opened
    assert "localhost" in meshcat.web_url() or "127.0.0.1" in meshcat.web_url()


def test_the_station_with_meshcat_sends_no_lcm_multicast(demo_path):
    from pickplace.scenario import load_scenario

    before = set(_own_sockets("udp"))
    make_station(load_scenario(demo_path), meshcat=local_meshcat())
    assert set(_own_sockets("udp")) == before
    # the check sees an LCM multicast socket when there is one
    lcm = DrakeLcm()
    assert set(_own_sockets("udp")) != before
    del lcm
