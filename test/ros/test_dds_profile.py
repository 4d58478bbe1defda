"""The shipped Fast DDS profile and when it applies (issue 13.6): the user's own setting wins."""
from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from wavy_triangulation.ros.dds_profile import PROFILE, PROFILE_VARIABLE, apply_profile

NS = {'p': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}


def test_profile_keeps_the_default_transports_with_large_buffers():
    root = ET.parse(PROFILE).getroot()
    kinds = {d.findtext('p:transport_id', namespaces=NS): d for d in root.iterfind('.//p:transport_descriptor', NS)}
    types = {d.findtext('p:type', namespaces=NS) for d in kinds.values()}
    assert types == {'UDPv4', 'SHM'}  # what a participant on default settings has: no TCP, nothing replaced
    udp = next(d for d in kinds.values() if d.findtext('p:type', namespaces=NS) == 'UDPv4')
    assert int(udp.findtext('p:receiveBufferSize', namespaces=NS)) >= 4 * 640 * 480 * 2  # stereo pairs in flight
    shm = next(d for d in kinds.values() if d.findtext('p:type', namespaces=NS) == 'SHM')
    assert int(shm.findtext('p:segment_size', namespaces=NS)) >= 10 * 640 * 480
    participant = root.find('.//p:participant', NS)
    assert participant.get('is_default_profile') == 'true'
    used = [t.text for t in participant.iterfind('.//p:userTransports/p:transport_id', NS)]
    assert sorted(used) == sorted(kinds)
    assert participant.findtext('.//p:useBuiltinTransports', namespaces=NS) == 'false'


def test_applied_on_a_clean_environment(tmp_path):
    env: dict[str, str] = {'ROS_DOMAIN_ID': '3'}
    setup = apply_profile(env, cwd=tmp_path)
    assert setup.applied and env[PROFILE_VARIABLE] == str(PROFILE) and PROFILE.is_file()
    env2 = {'RMW_IMPLEMENTATION': 'rmw_fastrtps_cpp'}
    assert apply_profile(env2, cwd=tmp_path).applied


@pytest.mark.parametrize('name, value', [
    ('FASTRTPS_DEFAULT_PROFILES_FILE', '/home/me/my_profile.xml'),
    ('FASTDDS_DEFAULT_PROFILES_FILE', '/home/me/my_profile.xml'),
    ('FASTDDS_BUILTIN_TRANSPORTS', 'LARGE_DATA'),
    ('RMW_IMPLEMENTATION', 'rmw_cyclonedds_cpp'),
])
def test_the_users_setting_wins(tmp_path, name, value):
    env = {name: value}
    setup = apply_profile(env, cwd=tmp_path)
    assert not setup.applied and name in setup.reason
    assert env == {name: value}


def test_a_profile_in_the_working_directory_wins(tmp_path):
    (tmp_path / 'DEFAULT_FASTRTPS_PROFILES.xml').write_text('<profiles/>')
    env: dict[str, str] = {}
    assert not apply_profile(env, cwd=tmp_path).applied and env == {}
    env = {'SKIP_DEFAULT_XML_FILE': '1'}  # Fast DDS would not load it: ours applies
    assert apply_profile(env, cwd=tmp_path).applied
