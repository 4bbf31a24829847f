"""Connection strings: every accepted and rejected spelling (MAVSDK cli_arg_test style)."""
import pytest

from ruvifist_hil.mavlink.url import LinkUrlError, Serial, TcpIn, TcpOut, UdpIn, UdpOut, parse_url


@pytest.mark.parametrize("text, expected", [
    ("udpout:127.0.0.1:14550", UdpOut("127.0.0.1", 14550)),
    ("udpin:0.0.0.0:14550", UdpIn("0.0.0.0", 14550)),
    ("udpin:127.0.0.1:0", UdpIn("127.0.0.1", 0)),
    ("tcpin:0.0.0.0:5760", TcpIn("0.0.0.0", 5760)),
    ("tcp:192.168.2.2:5760", TcpOut("192.168.2.2", 5760)),
    ("udpout:localhost:14550", UdpOut("localhost", 14550)),
    ("udpin:[::1]:14550", UdpIn("::1", 14550)),
    ("  udpout:127.0.0.1:14550 ", UdpOut("127.0.0.1", 14550)),
    ("/dev/ttyUSB0,57600", Serial("/dev/ttyUSB0", 57600)),
    ("/dev/serial/by-id/usb-FTDI-if00,115200", Serial("/dev/serial/by-id/usb-FTDI-if00", 115200)),
    ("serial:/dev/ttyACM0,921600", Serial("/dev/ttyACM0", 921600)),
    ("COM3,57600", Serial("COM3", 57600)),
])
def test_accepted_links_parse_to_their_transport(text, expected):
    assert parse_url(text) == expected


@pytest.mark.parametrize("text", [
    "", "   ", "udp:127.0.0.1:14550",  # pymavlink's ambiguous 'udp:' is not guessed
    "udpbcast:255.255.255.255:14550", "mcast:", "ws:127.0.0.1:80", "udpout://127.0.0.1:14550",
    "udpout:127.0.0.1", "udpout::14550", "udpout:127.0.0.1:99999", "udpout:127.0.0.1:port",
    "udpout:127.0.0.1:0", "tcp:127.0.0.1:0", "127.0.0.1:14550", "/dev/ttyUSB0",
    "/dev/ttyUSB0,57601", "/dev/ttyUSB0,fast", "mission.tlog", "/usr/bin/firmware.elf", "COM3",
])
def test_rejected_links_are_errors_not_guesses(text):
    with pytest.raises(LinkUrlError):
        parse_url(text)


def test_str_round_trips():
    for text in ["udpin:0.0.0.0:14550", "udpout:127.0.0.1:14550", "tcpin:0.0.0.0:5760",
                 "tcp:10.0.0.1:5760", "/dev/ttyUSB0,57600"]:
        assert str(parse_url(text)) == text


def test_cli_rejects_unknown_scheme_with_exit_code_2(capsys):
    from ruvifist_hil.cli import main

    assert main(["sim", "--gcs", "udp:127.0.0.1:14550"]) == 2
    assert "unknown link" in capsys.readouterr().err


def test_a_loop_link_has_no_text_form_a_command_line_could_give(capsys):
    from ruvifist_hil.cli import main
    from ruvifist_hil.mavlink.url import Loop

    assert str(Loop("gcs0")) == "loop:gcs0"  # as links are named in logs and messages
    with pytest.raises(LinkUrlError, match="inside one process"):
        parse_url("loop:gcs0")
    assert main(["sim", "--gcs", "loop:gcs0"]) == 2
    assert "inside one process" in capsys.readouterr().err
