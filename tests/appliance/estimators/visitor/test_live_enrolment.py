"""Enrolment from the kiosk camera by command: through the estimator, and end to end through a
real pymodbus client on a running appliance with sim://kiosk; the model file holds features only."""

from __future__ import annotations

import struct
import zipfile

import numpy as np
import pytest
from pymodbus.client import ModbusTcpClient

from appliance.clock import RealClock
from appliance.errors import EstimatorError, InputError
from appliance.estimator import EstimatorContext
from appliance.estimators.visitor import store
from appliance.estimators.visitor.estimator import VisitorEstimator, VisitorParams
from appliance.estimators.visitor.live import EnrolState
from appliance.estimators.visitor.recognizer import enrolment_features
from drivers.samples import Frame
from simulator.kiosk import KioskScene
from simulator.scenario import load_scenario
from tests.firmware_bridge.conftest import output, running, wait_for

from .kiosk_faces import crops

OTHERS = 6  # people enrolled beforehand who never visit the kiosk (drawn identities 10-15)


@pytest.fixture(scope="module")
def others():
    enrolment = store.EMPTY
    for n in range(OTHERS):
        rows = np.concatenate([enrolment_features(c) for c in crops(10 + n, 4, 0)])
        enrolment = enrolment.add(f"other{n}", rows)
    return enrolment


@pytest.fixture
def model(others, tmp_path):
    path = tmp_path / "visitors.npz"
    store.save(others, path)
    return path


def assert_features_only(path):
    """The npz holds the metadata, float32 feature rows and their labels: no image of any kind."""
    with zipfile.ZipFile(path) as archive:
        assert sorted(archive.namelist()) == ["features.npy", "labels.npy", "meta.npy"]
    with np.load(path, allow_pickle=False) as data:
        assert data["features"].dtype == np.float32 and data["features"].ndim == 2
        assert data["labels"].dtype == np.int64
    assert path.stat().st_mode & 0o777 == 0o600


def estimator(model, **params):
    return VisitorEstimator(VisitorParams(model_file=str(model), **params),
                            EstimatorContext("visitor", None, RealClock(), 15.0))


def test_enroll_face_captures_the_visitor_then_names_them_and_remove_person_forgets(model):
    visitor = estimator(model, live_enrolment=True, enrol_frames=5, enrol_interval_s=0.3)
    scene = KioskScene(load_scenario("kiosk"), seed=2)  # visitor 0 stands there for 6 s first
    visitor.command("enroll_face", OTHERS)
    states = []
    for index in range(0, 80, 2):
        t = index / 15.0
        result = visitor.step({"camera": Frame(scene.render(t, index), 1000.0 + t, index)}, t)
        states.append(result.values["enrol_state"])
        if result.values["enrol_state"] == EnrolState.ENROLLED:
            break
    assert states[0] == EnrolState.CAPTURING and states[-1] == EnrolState.ENROLLED, states
    enrolment = store.load(model)
    assert enrolment.names == (*(f"other{n}" for n in range(OTHERS)), f"person{OTHERS}")
    assert np.count_nonzero(enrolment.labels == OTHERS) == 5 * 14  # 5 faces, 14 variants each
    assert_features_only(model)
    named = []
    for index in range(45, 85, 2):  # visitor 0 still there: now enrolled as person OTHERS
        t = index / 15.0
        result = visitor.step({"camera": Frame(scene.render(t, index), 1000.0 + t, index)}, t)
        named.append(result.values["identity"])
    # named, or at worst unknown (the synthetic faces are alike); never taken for someone else
    assert named.count(OTHERS) >= 0.5 * len(named) and set(named) <= {OTHERS, -1}, named
    assert result.values["people_enrolled"] == OTHERS + 1
    visitor.command("remove_person", OTHERS)
    assert store.load(model).names == tuple(f"other{n}" for n in range(OTHERS))
    assert len(visitor.recognizer.names) == OTHERS
    assert_features_only(model)


@pytest.fixture
def one_person(others, tmp_path):
    """A model file of one person: too few to recognise, so loading it builds no models."""
    path = tmp_path / "one.npz"
    store.save(store.EMPTY.add("other0", others.features[others.labels == 0]), path)
    return path


def test_live_enrolment_is_refused_when_off_and_for_an_index_past_the_next(one_person):
    model = one_person
    before = model.read_bytes()
    visitor = estimator(model)
    with pytest.raises(EstimatorError, match="live_enrolment is off"):
        visitor.command("enroll_face", 0)
    with pytest.raises(EstimatorError, match="live_enrolment is off"):
        visitor.command("remove_person", 0)
    visitor = estimator(model, live_enrolment=True)
    with pytest.raises(EstimatorError, match="the next is 1"):
        visitor.command("enroll_face", 2)
    with pytest.raises(EstimatorError, match="1 enrolled"):
        visitor.command("remove_person", 1)
    assert model.read_bytes() == before


def test_a_capture_without_a_face_fails_and_leaves_the_file(one_person):
    model = one_person
    before = model.read_bytes()
    visitor = estimator(model, live_enrolment=True, enrol_timeout_s=1.0)
    visitor.command("enroll_face", 1)
    blank = np.full((480, 640), 90, np.uint8)
    for index in range(20):
        result = visitor.step({"camera": Frame(blank, 1000.0 + index / 10, index)}, index / 10)
    assert result.values["enrol_state"] == EnrolState.FAILED
    assert model.read_bytes() == before


KIOSK = """
[loop]
rate_hz = 15
[devices.cam]
url = "sim://kiosk?seed=2&fps=15"
[estimators.visitor]
camera = "cam"
rate_hz = 15
model_file = "{model}"
live_enrolment = {live}
enrol_frames = 3
enrol_interval_s = 0.2
[outputs.modbus]
allow_writes = true
[outputs.modbus_tcp]
port = 0
"""


def _reader(client, server):
    block = server.bridge.map.block("visitor")
    fields = {f.name.split(".")[-1]: f for f in block.fields}

    def value(name):
        f = fields[name]
        words = client.read_input_registers(f.address, count=f.registers, device_id=1).registers
        return struct.unpack(">h" if f.dtype == "int16" else ">H", struct.pack(">H", words[0]))[0]
    return value


def _command(server, name):
    return next(c.address for c in server.bridge.map.commands if c.name == f"visitor.{name}")


def test_enrolment_over_modbus_on_a_running_kiosk(model):
    with running(KIOSK.format(model=model, live="true"), estimators="") as appliance:
        server = output(appliance, "ModbusTcpOutput")
        port = wait_for(lambda: server.address, what="listening")[1]
        client = ModbusTcpClient("127.0.0.1", port=port, timeout=3)
        assert client.connect()
        try:
            value = _reader(client, server)
            wait_for(lambda: value("face_present") == 1, what="visitor 0 in front")
            assert not client.write_register(_command(server, "enroll_face"), OTHERS, device_id=1).isError()
            wait_for(lambda: value("enrol_state") == EnrolState.ENROLLED, timeout=20, what="enrolled")
            assert store.load(model).names[-1] == f"person{OTHERS}"
            assert_features_only(model)
            wait_for(lambda: value("people_enrolled") == OTHERS + 1, what="the model reloaded")
            assert not client.write_register(_command(server, "remove_person"), OTHERS,
                                             device_id=1).isError()
            wait_for(lambda: value("people_enrolled") == OTHERS, what="the person removed")
            assert len(store.load(model).names) == OTHERS
            assert_features_only(model)
        finally:
            client.close()


def test_enrolment_over_modbus_is_refused_while_live_enrolment_is_off(model):
    before = model.read_bytes()
    with running(KIOSK.format(model=model, live="false"), estimators="") as appliance:
        server = output(appliance, "ModbusTcpOutput")
        port = wait_for(lambda: server.address, what="listening")[1]
        client = ModbusTcpClient("127.0.0.1", port=port, timeout=3)
        assert client.connect()
        try:
            client.write_register(_command(server, "enroll_face"), 0, device_id=1)
            result = wait_for(lambda: client.read_holding_registers(9000, count=1, device_id=1)
                              .registers[0] in (1, 2), what="the command to run")
            assert client.read_holding_registers(9000, count=1, device_id=1).registers[0] == 2, result
        finally:
            client.close()
    assert model.read_bytes() == before


def test_enrolment_over_opcua_methods_on_a_running_kiosk(model):
    import asyncio

    from asyncua import Client, ua

    from tests.appliance.broker import free_port

    port = free_port()
    text = ('[site]\nname = "kiosk-test"\n' + KIOSK.format(model=model, live="true")
            + f'[outputs.opcua]\nendpoint = "opc.tcp://127.0.0.1:{port}"\n'
              'security_policies = ["None"]\nallow_anonymous = true\nallow_writes = true\n')

    async def call(name: str, value: int) -> int:
        async with Client(f"opc.tcp://127.0.0.1:{port}", timeout=10) as client:
            ns = await client.get_namespace_index("urn:fieldsense:kiosk-test")
            visitor = await client.nodes.objects.get_child([f"{ns}:kiosk-test", f"{ns}:visitor"])
            method = await visitor.get_child([f"{ns}:{name}"])
            try:
                await visitor.call_method(method, ua.Variant(value, ua.VariantType.Int32))
                return ua.StatusCodes.Good
            except ua.UaStatusCodeError as exc:
                return exc.code

    with running(text, estimators="") as appliance:
        wait_for(lambda: output(appliance, "OpcuaOutput").updates > 1, what="values")
        assert asyncio.run(call("enroll_face", OTHERS + 1)) == ua.StatusCodes.BadRequestNotAllowed
        assert asyncio.run(call("enroll_face", OTHERS)) == ua.StatusCodes.Good
        wait_for(lambda: len(store.load(model).names) == OTHERS + 1, timeout=20, what="enrolled")
        assert_features_only(model)
        assert asyncio.run(call("remove_person", OTHERS)) == ua.StatusCodes.Good
        assert len(store.load(model).names) == OTHERS


def test_put_replaces_an_enrolled_index_in_place_and_adds_the_next():
    rows = np.ones((2, 3), np.float32)
    enrolment = store.EMPTY.add("ann", rows).add("bob", 2 * rows)
    replaced = enrolment.put(0, 5 * np.ones((4, 3), np.float32))
    assert replaced.names == ("ann", "bob")
    assert (replaced.features[replaced.labels == 0] == 5).all() and (replaced.labels == 0).sum() == 4
    assert (replaced.features[replaced.labels == 1] == 2).all()
    assert replaced.put(2, rows).names == ("ann", "bob", "person2")
    assert replaced.remove_at(0).names == ("bob",)
    with pytest.raises(InputError, match="the next is 2"):
        replaced.put(3, rows)
