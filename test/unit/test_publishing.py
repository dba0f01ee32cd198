# Copyright 2026 soft_ilc_ros maintainers
#
# Redistribution and use in source and binary forms, with or without
# modification, are permitted provided that the following conditions are met:
#
#    * Redistributions of source code must retain the above copyright
#      notice, this list of conditions and the following disclaimer.
#
#    * Redistributions in binary form must reproduce the above copyright
#      notice, this list of conditions and the following disclaimer in the
#      documentation and/or other materials provided with the distribution.
#
#    * Neither the name of the copyright holder nor the names of its
#      contributors may be used to endorse or promote products derived from
#      this software without specific prior written permission.
#
# THIS SOFTWARE IS PROVIDED BY THE COPYRIGHT HOLDERS AND CONTRIBUTORS "AS IS"
# AND ANY EXPRESS OR IMPLIED WARRANTIES, INCLUDING, BUT NOT LIMITED TO, THE
# IMPLIED WARRANTIES OF MERCHANTABILITY AND FITNESS FOR A PARTICULAR PURPOSE
# ARE DISCLAIMED. IN NO EVENT SHALL THE COPYRIGHT HOLDER OR CONTRIBUTORS BE
# LIABLE FOR ANY DIRECT, INDIRECT, INCIDENTAL, SPECIAL, EXEMPLARY, OR
# CONSEQUENTIAL DAMAGES (INCLUDING, BUT NOT LIMITED TO, PROCUREMENT OF
# SUBSTITUTE GOODS OR SERVICES; LOSS OF USE, DATA, OR PROFITS; OR BUSINESS
# INTERRUPTION) HOWEVER CAUSED AND ON ANY THEORY OF LIABILITY, WHETHER IN
# CONTRACT, STRICT LIABILITY, OR TORT (INCLUDING NEGLIGENCE OR OTHERWISE)
# ARISING IN ANY WAY OUT OF THE USE OF THIS SOFTWARE, EVEN IF ADVISED OF THE
# POSSIBILITY OF SUCH DAMAGE.


"""
LatestPublisher: the caller never waits, the newest item is published, drops are counted.

And the DDS transport the nodes pick before ``rclpy.init`` (no Fast DDS shared memory, whose port
health check sleeps 333 ms in the writing thread): ``configure_dds_transport``.
"""
from pathlib import Path
import threading
import time

import pytest
from soft_ilc_ros.driver.publishing import LatestPublisher


def wait_for(pred, timeout=5.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.005)
    return bool(pred())


def test_offer_with_handoff_returns_once_published_and_never_waits_longer():
    release = threading.Event()
    got = []

    def publish(item):
        if item == 'blocked':
            release.wait(10.0)
        got.append(item)

    pub = LatestPublisher(publish, name='test_handoff')
    try:
        for i in range(50):          # each offer returns after its own item was published
            assert pub.offer(i, handoff=5.0)
            assert got[-1] == i
        assert pub.stats()['dropped'] == 0
        # a publish that blocks: the offer gives up after its handoff, the publish goes on
        pub.offer('blocked', handoff=0.05)
        assert not release.is_set() and got[-1] == 49
        pub.offer('next', handoff=0.05)         # still blocked: left for later, no wait beyond
        assert not release.is_set()
        release.set()
        assert wait_for(lambda: got[-2:] == ['blocked', 'next'])
    finally:
        release.set()
        pub.close()


def test_offer_never_waits_for_a_blocked_publish_and_the_newest_item_wins():
    release = threading.Event()
    got = []

    def publish(item):
        got.append(item)
        if item == 0:
            release.wait(10.0)          # the first publish blocks until released

    pub = LatestPublisher(publish, name='test_publisher')
    try:
        assert pub.offer(0)
        assert wait_for(lambda: got == [0])
        done = threading.Event()

        def offer_many():
            for i in range(1, 101):
                pub.offer(i)
            done.set()
        threading.Thread(target=offer_many, daemon=True).start()
        # the offers complete while publish(0) is still blocked: the caller never waited
        assert done.wait(5.0) and not release.is_set()
        release.set()
        assert wait_for(lambda: got[-1] == 100)
        assert got == [0, 100]                  # items 1..99 were replaced by newer ones
        st = pub.stats()
        assert st['offered'] == 101 and st['published'] == 2 and st['dropped'] == 99
    finally:
        release.set()
        pub.close()
    assert not pub.alive


def test_a_failing_publish_is_counted_and_the_thread_goes_on():
    errors = []

    def publish(item):
        if item == 'bad':
            raise RuntimeError('writer gone')

    pub = LatestPublisher(publish, on_error=errors.append)
    try:
        pub.offer('bad')
        assert wait_for(lambda: pub.stats()['errors'] == 1)
        pub.offer('good')
        assert wait_for(lambda: pub.stats()['published'] == 1)
        assert [str(e) for e in errors] == ['writer gone']
    finally:
        pub.close()


DDS = Path(__file__).resolve().parents[2] / 'config' / 'dds'
ONLY, DISCOVERY = DDS / 'localhost_only.xml', DDS / 'localhost_discovery.xml'


def configure(env):
    from soft_ilc_ros.nodes.ros_common import configure_dds_transport
    env = dict(env)
    said = configure_dds_transport(env, profiles={'localhost_only.xml': str(ONLY),
                                                  'localhost_discovery.xml': str(DISCOVERY)})
    return env, said


@pytest.mark.parametrize('scope', ['', 'SUBNET', 'SYSTEM_DEFAULT'])
def test_default_discovery_keeps_fast_dds_defaults_without_shared_memory(scope):
    env, said = configure({'ROS_AUTOMATIC_DISCOVERY_RANGE': scope} if scope else {})
    assert env['FASTDDS_BUILTIN_TRANSPORTS'] == 'UDPv4' and 'shared-memory transport off' in said
    assert 'FASTRTPS_DEFAULT_PROFILES_FILE' not in env
    assert env.get('ROS_AUTOMATIC_DISCOVERY_RANGE', '') == scope


@pytest.mark.parametrize('given, used', [(None, DISCOVERY), (ONLY, ONLY), (DISCOVERY, DISCOVERY)],
                         ids=['no-profile', 'localhost-only', 'localhost-discovery'])
def test_localhost_runs_as_subnet_with_a_profile_saying_the_same_without_shm(given, used):
    env = {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'ROS_STATIC_PEERS': '192.168.0.7'}
    if given:
        env['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(given)
    env, said = configure(env)
    # rmw_fastrtps adds shared memory under LOCALHOST, not under SUBNET
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    assert Path(env['FASTRTPS_DEFAULT_PROFILES_FILE']).samefile(used)
    assert env['ROS_STATIC_PEERS'] == '192.168.0.7'          # rmw adds them under SUBNET too
    assert 'FASTDDS_BUILTIN_TRANSPORTS' not in env and str(used) in said


def test_the_profiles_have_no_shared_memory_and_localhosts_discovery():
    for xml in (ONLY.read_text(), DISCOVERY.read_text()):
        assert '<type>SHM</type>' not in xml and '<useBuiltinTransports>false' in xml
        assert '<maxInitialPeersRange>32</maxInitialPeersRange>' in xml     # as rmw_fastrtps
        initial = xml[xml.index('<initialPeersList>'):xml.index('</initialPeersList>')]
        assert '<address>127.0.0.1</address>' in initial
        assert 'metatrafficMulticastLocatorList' not in xml     # no multicast discovery
    only = ONLY.read_text()
    assert only.count('<address>127.0.0.1</address>') == 3      # sockets, unicast, initial peer
    assert '<interfaceWhiteList>' not in DISCOVERY.read_text()  # every interface, as LOCALHOST


@pytest.mark.parametrize('env', [
    {'SOFT_ILC_DDS_SHM': '1'},
    {'SOFT_ILC_DDS_SHM': '1', 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'},
    {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'},
    {'FASTDDS_BUILTIN_TRANSPORTS': 'LARGE_DATA'},
    {'FASTRTPS_DEFAULT_PROFILES_FILE': '/etc/mine.xml'},
    {'FASTRTPS_DEFAULT_PROFILES_FILE': '/etc/mine.xml', 'ROS_AUTOMATIC_DISCOVERY_RANGE':
     'LOCALHOST'},
    {'ROS_AUTOMATIC_DISCOVERY_RANGE': 'OFF'},
    {'ROS_LOCALHOST_ONLY': '1'},
], ids=['opt-out', 'opt-out-localhost', 'cyclone', 'user-builtin', 'user-profile',
        'user-profile-localhost', 'off', 'localhost-only'])
def test_a_users_own_choice_is_left_alone(env):
    out, said = configure(env)
    assert out == env and said == ''
