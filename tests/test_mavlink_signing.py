"""MAVLink 2 signing (--signing-key): unsigned, wrongly signed and replayed state changes are ignored, a
correctly signed one is accepted, reading stays open, and everything the vehicle sends is signed.

Every claim is checked on the vehicle (armed or not; a parameter's value in an acknowledged read taken after
the vehicle has received and rejected the write), against three clients on one endpoint: an unsigned one,
one signing with the wrong key, and the pilot signing with the right key."""

from __future__ import annotations

import hashlib

import pytest
from pymavlink.dialects.v20 import ardupilotmega as m

from flightstack.mavlink.link import Link
from flightstack.mavlink.signing import load_signing_key, signing_timestamp_now
from mavlink_sitl import Gcs, SitlThread

KEY = hashlib.sha256(b"correct horse battery staple").digest()
ARM = m.MAV_CMD_COMPONENT_ARM_DISARM


def test_key_file_formats(tmp_path):
    hex_file, raw_file, phrase_file, empty = (tmp_path / n for n in ("hex", "raw", "phrase", "empty"))
    hex_file.write_text(KEY.hex().upper() + "\n")
    raw_file.write_bytes(KEY)
    phrase_file.write_text("correct horse battery staple\n")        # MAVProxy: signing setup <passphrase>
    empty.write_text("  \n")
    assert load_signing_key(hex_file) == load_signing_key(raw_file) == load_signing_key(phrase_file) == KEY
    with pytest.raises(ValueError):
        load_signing_key(empty)


def _link(sitl: SitlThread, gcs: Gcs) -> Link:
    """The vehicle's link to one client (the udpin transport names it after the client's address)."""
    name = f"<-127.0.0.1:{gcs.conn.port.getsockname()[1]}"
    assert sitl.wait(lambda: any(lk.name.endswith(name) for lk in sitl.endpoint.links), 5.0), "no link"
    return next(lk for lk in sitl.endpoint.links if lk.name.endswith(name))


def _refused(sitl: SitlThread, link: Link, send) -> bool:
    """``send()``; True once the vehicle has received the frame and refused it for its signature (the
    caller checks the vehicle's state first, so a vehicle that obeys fails on that state)."""
    before = link.rx_unsigned_rejected
    send()
    return sitl.wait(lambda: link.rx_unsigned_rejected > before, 3.0)


def _rtl_alt_m(gcs: Gcs) -> float:
    """RTL_ALT as the vehicle answers a PARAM_REQUEST_READ (sent only now, so the answer is current)."""
    gcs.drain()
    gcs.mav.param_request_read_send(1, 1, b"RTL_ALT", -1)
    value = gcs.recv("PARAM_VALUE", 5.0, lambda p: p.param_id == "RTL_ALT")
    assert value is not None, "no PARAM_VALUE for RTL_ALT"
    return value.param_value


def _arm_result(gcs: Gcs, arm: int) -> int | None:
    """COMMAND_ACK.result of an acknowledged arm (1) / disarm (0), None without an ACK."""
    gcs.drain()
    ack = gcs.command(ARM, arm)
    return None if ack is None else ack.result


def _send_arm(gcs: Gcs) -> None:
    """An arm COMMAND_LONG, once: no retransmission, so one refusal is one frame."""
    gcs.mav.command_long_send(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0)


def _disarm_frame(gcs: Gcs) -> bytes:
    """A signed disarm COMMAND_LONG, packed (and so stamped) once, to be written more than once."""
    return m.MAVLink_command_long_message(1, 1, ARM, 0, 0, 0, 0, 0, 0, 0, 0).pack(gcs.mav)


def test_signing_gates_state_changes(tmp_path):
    """Unsigned and wrongly signed ARM and PARAM_SET: received, refused, no ACK on the sender's own link,
    the vehicle disarmed and RTL_ALT unchanged in a read taken afterwards; the same, signed, arms and sets.
    A signed frame replayed is refused; a forged far-future timestamp does not lock the pilot out."""
    parm = tmp_path / "sitl.parm"
    parm.write_text("DISARM_DELAY 0\n")            # no auto-disarm on the ground: every arm/disarm is a command's
    with SitlThread(["udpin:127.0.0.1:0"], speedup=2.0, signing_key=KEY, params_path=parm) as sitl:
        url = f"udpout:127.0.0.1:{sitl.endpoint.local_addresses[0][1]}"
        ap, params = sitl.ap, sitl.sim.params
        sitl.wait_armable()
        rtl_alt_m = params["RTL_ALT"]
        with Gcs(url) as plain, Gcs(url, source_system=254, signing_key=bytes(32)) as forger, \
                Gcs(url, source_system=253, signing_key=KEY) as pilot:
            # the forger parses every frame whatever its signature: it would see an ACK if one came back
            forger.mav.signing.allow_unsigned_callback = lambda _mav, _msg_id: True
            for gcs in (plain, forger, pilot):     # hello (not a GCS heartbeat: no link-loss failsafe here)
                gcs.mav.heartbeat_send(m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            plain_link, forger_link, pilot_link = (_link(sitl, g) for g in (plain, forger, pilot))
            for gcs in (plain, forger, pilot):
                hb = gcs.recv("HEARTBEAT", 5.0, lambda h: h.get_srcComponent() == 1)
                assert hb is not None and hb.get_header().incompat_flags & m.MAVLINK_IFLAG_SIGNED
            assert pilot.recv("HEARTBEAT", 5.0, lambda h: h.get_srcComponent() == 1).get_signed()  # our key

            # unsigned: refused without an answer on its own link, the vehicle stays disarmed
            refused = _refused(sitl, plain_link, lambda: _send_arm(plain))
            assert plain.recv("COMMAND_ACK", 1.0) is None and not ap.armed and refused
            # wrongly signed: the same
            refused = _refused(sitl, forger_link, lambda: _send_arm(forger))
            assert forger.recv("COMMAND_ACK", 1.0) is None and not ap.armed and refused
            assert forger_link.mav.signing.badsig_count > 0          # it was signed, just not with our key
            # parameter writes: received, refused; a read afterwards still answers the old value
            for gcs, link in ((plain, plain_link), (forger, forger_link)):
                refused = _refused(sitl, link, lambda: gcs.mav.param_set_send(1, 1, b"RTL_ALT", rtl_alt_m + 15.0,
                                                                              m.MAV_PARAM_TYPE_REAL32))
                assert _rtl_alt_m(plain) == rtl_alt_m == params["RTL_ALT"] and refused  # reads need no signature

            # a forged frame with a far-future timestamp on the pilot's stream must not lock the pilot out
            fake = m.MAVLink(None, 253, 190)
            fake.signing.secret_key, fake.signing.sign_outgoing = bytes(range(32)), True
            fake.signing.link_id = pilot.mav.signing.link_id
            fake.signing.timestamp = signing_timestamp_now() + 10**9
            assert _refused(sitl, pilot_link, lambda: pilot.conn.write(m.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
                                                                       .pack(fake)))

            # correctly signed: the same write and the same command are carried out
            pilot.drain()
            pilot.mav.param_set_send(1, 1, b"RTL_ALT", rtl_alt_m + 15.0, m.MAV_PARAM_TYPE_REAL32)
            assert pilot.recv("PARAM_VALUE", 5.0, lambda p: p.param_id == "RTL_ALT") is not None
            assert _rtl_alt_m(plain) == rtl_alt_m + 15.0 == params["RTL_ALT"]
            assert _arm_result(pilot, 1) == m.MAV_RESULT_ACCEPTED and ap.armed
            assert pilot.recv("HEARTBEAT", 5.0, lambda h: h.get_srcComponent() == 1
                              and h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED) is not None

            # a signed frame replayed: the first copy disarms, the second, after a re-arm, is ignored
            frame = _disarm_frame(pilot)
            pilot.conn.write(frame)
            ack = pilot.recv("COMMAND_ACK", 5.0, lambda a: a.command == ARM)
            assert ack is not None and ack.result == m.MAV_RESULT_ACCEPTED and not ap.armed
            assert _arm_result(pilot, 1) == m.MAV_RESULT_ACCEPTED and ap.armed
            refused = _refused(sitl, pilot_link, lambda: pilot.conn.write(frame))
            assert pilot.recv("COMMAND_ACK", 1.0) is None and ap.armed and refused
            assert _arm_result(pilot, 0) == m.MAV_RESULT_ACCEPTED and not ap.armed
