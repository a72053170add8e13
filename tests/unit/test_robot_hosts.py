"""DEMOAT_ROBOT_HOSTS: the robot URLs the main server will call. By default loopback and private
networks; addresses, networks, names and *.domains configurable; everything else, the cloud's
metadata address and IPv4 hidden in IPv6 included, refused in words."""

from __future__ import annotations

import pytest

from server.robot_hosts import DEFAULT_ROBOT_HOSTS, RobotHostRefused, RobotHosts
from server.settings import Settings

DEFAULT = RobotHosts.parse(DEFAULT_ROBOT_HOSTS)


@pytest.mark.parametrize(
    "url",
    [
        "http://127.0.0.1:8765",
        "http://localhost:8765/",
        "http://[::1]:8765",
        "http://10.2.3.4:8765",
        "https://172.31.255.254",
        "http://192.168.1.20:8765",
        "http://[fd12:3456::1]:8765",
    ],
)
def test_loopback_and_private_addresses_are_allowed_by_default(url):
    DEFAULT.check(url)


@pytest.mark.parametrize(
    "url",
    [
        "http://169.254.169.254/latest/meta-data",  # the cloud's metadata service (link-local)
        "http://8.8.8.8:8765",
        "http://172.32.0.1",  # just past 172.16.0.0/12
        "http://[::ffff:169.254.169.254]/",  # IPv4 written as IPv6
        "http://[2001:4860::8888]:80",
        "http://0.0.0.0:8765",
    ],
)
def test_other_addresses_are_refused_saying_what_is_allowed(url):
    with pytest.raises(RobotHostRefused, match=r"will not call .*DEMOAT_ROBOT_HOSTS \(127\.0\.0\.0/8, ::1, 10\.0"):
        DEFAULT.check(url)


def test_a_name_is_checked_by_the_addresses_it_resolves_to_or_allowed_by_name():
    DEFAULT.check("http://localhost.:8765")  # resolves to loopback (and is listed)
    with pytest.raises(RobotHostRefused, match="does not resolve"):
        DEFAULT.check("http://no-such-robot.invalid:8765")
    hosts = RobotHosts.parse(("10.0.0.0/8", "arm.example.org", "*.lab.example"))
    hosts.check("http://arm.example.org:8765")
    hosts.check("http://robot1.lab.example:8765")
    hosts.check("http://a.b.lab.example:8765")
    for url in ("http://lab.example:1", "http://evil-lab.example:1", "http://127.0.0.1:8765", "http://[::1]:1"):
        with pytest.raises(RobotHostRefused):
            hosts.check(url)
    with pytest.raises(RobotHostRefused, match="names no host"):
        hosts.check("http://:8765")


def test_the_setting_is_comma_separated_and_a_malformed_entry_stops_the_start(monkeypatch):
    monkeypatch.setenv("DEMOAT_ROBOT_HOSTS", " 10.0.0.0/8, arm.example.org ,")
    assert Settings().robot_hosts == ("10.0.0.0/8", "arm.example.org")
    assert Settings(robot_hosts=["192.168.0.0/16"]).robot_hosts == ("192.168.0.0/16",)
    monkeypatch.setenv("DEMOAT_ROBOT_HOSTS", "10.0.0.0/8,robot one")
    with pytest.raises(ValueError, match="'robot one' is neither an address, a network"):
        Settings()
    monkeypatch.delenv("DEMOAT_ROBOT_HOSTS")
    assert Settings().robot_hosts == DEFAULT_ROBOT_HOSTS
