"""Fast paths against their reference implementations.

The scalar RK4 of each model (bit-identical to the generic numpy RK4, events included), the
closed loop with and without it, the setpoint's float arithmetic, the raw-CDR JointState I/O
of the loop nodes (against rclpy's serializer and `read_joint_state`'s rejections), and the
latency histogram.
"""
import math

import numpy as np
import pytest

import mems_sim.integrate as integ
from mems_control.ros import fast_io
from mems_control.loop.latency import LatencyStats
from mems_control.loop.rejection import InputRejected
from mems_control.ros.ros_io import joint_state, ns_to_stamp, read_joint_state
from mems_control.numerics.setpoints import FlatSetpoint, Reference
from mems_sim.integrate import integrate_period, rk4_integrate
from mems_sim.models import make_model
from mems_sim.simulator import PlantSimulator

# on purpose: a non-finite sub-step (x3 = 1e110, x3³ overflows) takes the generic report
pytestmark = pytest.mark.filterwarnings(
    r'ignore:(overflow|invalid value) encountered in scalar:RuntimeWarning:mems_sim\.models')


@pytest.fixture
def generic_only():
    keep = integ.FAST_PATH
    yield
    integ.FAST_PATH = keep


def both_paths(*args, **kw):
    keep = integ.FAST_PATH
    try:
        integ.FAST_PATH = True
        fast = integrate_period(*args, **kw)
        integ.FAST_PATH = False
        ref = integrate_period(*args, **kw)
    finally:
        integ.FAST_PATH = keep
    return fast, ref


def assert_same(fast, ref):
    assert fast[0] == ref[0] and fast[2] == ref[2], (fast, ref)
    assert np.array_equal(fast[1], ref[1]), (fast[1], ref[1])     # bit for bit


@pytest.mark.parametrize('mode', ['voltage', 'carrier'])
@pytest.mark.parametrize('with_force', [False, True])
def test_vdp_scalar_rk4_is_bit_identical_to_the_generic_rk4(mode, with_force):
    rng = np.random.default_rng(3)
    model = make_model('vdp_duffing', {'delta': 1.3, 'nu': 0.7}, input_mode=mode)
    for _ in range(400):
        x = rng.uniform(-2.5, 2.5, 4)
        u, t = float(rng.uniform(-30, 30)), float(rng.uniform(0, 100))
        d = rng.normal(0, 0.2, 4) if with_force else None
        fast, ref = both_paths(model, t, x, u, float(rng.choice([0.01, 0.003])),
                               int(rng.integers(1, 12)), d)
        assert_same(fast, ref)
    # the generic path is what rk4_integrate computes on model.rhs (+ d)
    d = np.array([0.1, -0.2, 0.05, 0.3]) if with_force else np.zeros(4)
    _, ref, _ = rk4_integrate(lambda t_, x_, u_: model.rhs(t_, x_, u_) + d, 0.5, x, 2.0, 0.01, 10)
    fast = integrate_period(model, 0.5, x, 2.0, 0.01, 10, d if with_force else None)[1]
    if with_force:
        assert np.array_equal(fast, ref)
    else:
        np.testing.assert_allclose(fast, ref, rtol=1e-15, atol=0)


def test_microactuator_scalar_rk4_is_bit_identical_including_contact():
    rng = np.random.default_rng(4)
    model = make_model('microactuator', {'zeta': 0.4, 'r_e': 0.8})
    contacts = 0
    for k in range(600):
        s = np.array([rng.uniform(0.3, 0.99), rng.uniform(-1, 3), rng.uniform(0, 2.5)])
        u = float(rng.uniform(0, 4))
        d = rng.normal(0, 0.1, 3) if k % 2 else None
        stop = model.in_contact if k % 3 else None
        fast, ref = both_paths(model, 0.0, s, u, 0.2, 10, d, stop)
        assert_same(fast, ref)
        contacts += ref[2] == 'contact'
    assert contacts > 10, 'the sample must include contact events'


def test_non_finite_sub_step_falls_back_to_the_generic_report():
    model = make_model('vdp_duffing', {'delta': 5.0})
    x = np.array([1.0, 0.0, 1e110, 0.0])         # x3³ overflows (float ** raises, numpy: inf)
    fast, ref = both_paths(model, 0.0, x, 0.0, 0.01, 10)
    assert ref[2] == 'non_finite'
    assert_same(fast, ref)


def test_plant_simulator_trajectory_identical_on_both_paths(generic_only):
    model = make_model('vdp_duffing', input_mode='carrier')
    runs = []
    for fast in (True, False):
        integ.FAST_PATH = fast
        sim = PlantSimulator(model, [1.0, 0.0, 0.5, 0.0], 0.01, 10, sigma_w=0.05, seed=7,
                             disturbance_bias=[0.0, 0.01, 0.0, -0.02])
        xs = []
        for k in range(300):
            sim.step(math.sin(0.05 * k))
            xs.append(sim.x.copy())
        runs.append(np.array(xs))
    assert np.array_equal(runs[0], runs[1])


def test_closed_loop_identical_on_both_paths(generic_only):
    from mems_control.tools.bench.problems import build_core
    from mems_control.loop.closed_loop import run_loop
    outs = []
    for fast in (True, False):
        integ.FAST_PATH = fast
        _, (sim, est, ctrl, _) = build_core(duration=1.0)
        outs.append(run_loop(sim, est, ctrl, 100))
    for key in ('x', 'x_hat', 'u', 'x_d'):
        assert np.array_equal(outs[0][key], outs[1][key]), key


def reference_derivatives(ref, t):
    """Return the array form Reference.derivatives had: d += a·[s, ωc, −ω²s, −ω³c, ω⁴s]."""
    d = np.zeros(5)
    d[0] = ref.offset
    for a, w, phi in ref.sines:
        arg = w * t + phi
        s, c = math.sin(arg), math.cos(arg)
        d += a * np.array([s, w * c, -w * w * s, -w ** 3 * c, w ** 4 * s])
    return d


def test_setpoint_float_arithmetic_equals_the_array_form():
    ref = Reference('sines', 0.3, [0.8, -0.25, 0.1], [0.5, 1.7, 3.1], [0.0, 0.4, -1.0])
    sp = FlatSetpoint(make_model('vdp_duffing'), ref)
    model = make_model('vdp_duffing')
    for t in np.linspace(0.0, 40.0, 257):
        d = reference_derivatives(ref, t)
        assert np.array_equal(ref.derivatives(t), d)
        x_d, ff = sp.at(t)
        assert np.array_equal(x_d, model.flat_to_state(d))
        assert ff == model.flat_to_input(d, t)


def test_setpoint_prepared_ahead_is_the_same_and_only_for_its_time():
    """`prepare(t)` then `at(t)`: the values a fresh setpoint gives at t, bit for bit.

    A prepared t is not returned for another t.
    """
    ref = Reference('sines', 0.1, [0.5, 0.2], [0.7, 2.3], [0.0, 1.0])
    sp, fresh = (FlatSetpoint(make_model('vdp_duffing'), ref) for _ in range(2))
    for k in range(200):
        t = k * 0.01
        if k % 3:
            sp.prepare(t)
        elif k % 2:
            sp.prepare(t + 0.01)                 # prepared for another tick: not used
        (x_d, ff), (x_ref, ff_ref) = sp.at(t), fresh.at(t)
        assert np.array_equal(x_d, x_ref) and ff == ff_ref


def test_setpoint_prepared_for_an_estimated_model_is_the_same():
    """`prepare(t, nominal=False)` then `at(t, model, d2, d4)`: a fresh setpoint's values.

    The derivatives kept serve an estimated model (other θ, model-error forces) after either
    kind of `prepare`, and `at(t)` still gives the nominal values; a t prepared for another
    tick is not used.
    """
    ref = Reference('sines', 0.1, [0.5, 0.2], [0.7, 2.3], [0.0, 1.0])
    nominal = make_model('vdp_duffing')
    sp, fresh = (FlatSetpoint(nominal, ref) for _ in range(2))
    for k in range(120):
        t = k * 0.01
        model = nominal.with_theta([0.9 + 0.002 * k, 1.1, 0.95, 1.05, 0.3])
        d2, d4 = 0.01 * math.sin(k), -0.02 * math.cos(k)
        sp.prepare(t + (0.01 if k % 4 == 3 else 0.0), nominal=k % 2 == 0)
        (x_d, ff), (x_ref, ff_ref) = sp.at(t, model, d2, d4), fresh.at(t, model, d2, d4)
        assert np.array_equal(x_d, x_ref) and ff == ff_ref
        (x_d, ff), (x_ref, ff_ref) = sp.at(t), fresh.at(t)
        assert np.array_equal(x_d, x_ref) and ff == ff_ref


# ----------------------------------------------------------------------------- fast_io
SHAPES = [(('x1', 'x3'), 'position', [0.25, -1.5e-300]),
          (('x1', 'x2', 'x3', 'x4'), 'position', [1.0, -2.0, 3.5, math.pi]),
          (('voltage',), 'effort', [-12.75]),
          (('x', 'v', 'q'), 'position', [0.1, 0.2, 0.3])]


def test_fast_io_self_test_passes_with_this_rclpy():
    assert fast_io.self_test()


@pytest.mark.parametrize('names,field,values', SHAPES)
def test_encoder_bytes_are_standard_jointstate(names, field, values):
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import JointState
    stamp = 98_765_432_123_456
    raw = fast_io.JointStateEncoder(names, field).encode(stamp, values)
    msg = deserialize_message(raw, JointState)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec) == divmod(stamp, 10 ** 9)
    assert list(msg.name) == list(names) and list(getattr(msg, field)) == values
    ref = joint_state(names, stamp, **{field: values})
    read = fast_io.JointStateReader(names, field).read
    for data in (raw, serialize_message(ref), ref):     # fast path, full decode, object
        got_stamp, got = read(data)
        assert got_stamp == stamp and np.array_equal(got, read_joint_state(ref, names, field))


def bad_messages():
    nan, inf = float('nan'), float('inf')
    return [joint_state(('voltage',), 5, effort=[nan]),
            joint_state(('voltage',), 5, effort=[-inf]),
            joint_state(('voltage',), 5, effort=[1.0, 2.0]),
            joint_state(('voltage',), 5),
            joint_state(('volts',), 5, effort=[1.0]),
            joint_state(('voltage', 'voltage'), 5, effort=[1.0, 2.0]),
            joint_state(('x1', 'x2'), 5, position=[1.0, 2.0]),
            joint_state(('voltage',), 5, position=[1.0], effort=[3.0])]


@pytest.mark.parametrize('index', range(8))
def test_reader_rejects_exactly_as_read_joint_state(index):
    from rclpy.serialization import serialize_message
    msg = bad_messages()[index]
    try:
        expected = ('ok', read_joint_state(msg, ('voltage',), 'effort').tolist())
    except InputRejected as exc:
        expected = ('rejected', exc.reason)
    read = fast_io.JointStateReader(('voltage',), 'effort').read
    for data in (serialize_message(msg), msg):
        try:
            got = ('ok', read(data)[1].tolist())
        except InputRejected as exc:
            got = ('rejected', exc.reason)
        assert got == expected
    # the fixed-offset path on the encoder's own bytes rejects non-finite values too
    raw = fast_io.JointStateEncoder(('voltage',), 'effort').encode(5, [float('nan')])
    with pytest.raises(InputRejected) as info:
        read(raw)
    assert info.value.reason == 'non_finite'


def test_writer_falls_back_to_message_objects_when_disabled(monkeypatch):
    from sensor_msgs.msg import JointState
    monkeypatch.setattr(fast_io, '_ENABLED', False)
    out = fast_io.writer(('x1', 'x3'))(10, np.array([1.0, 2.0]))
    assert isinstance(out, JointState) and list(out.position) == [1.0, 2.0]
    assert fast_io.raw() is False
    monkeypatch.setattr(fast_io, '_ENABLED', True)
    assert isinstance(fast_io.writer(('x1', 'x3'))(10, np.array([1.0, 2.0])), bytes)


@pytest.mark.parametrize('stamp', [0, 999_999_999, 1_000_000_000, 98_765_432_123_456,
                                   (2 ** 31 - 1) * 10 ** 9 + 999_999_999])
def test_clock_bytes_are_the_standard_clock_message(stamp):
    from rclpy.serialization import deserialize_message, serialize_message
    from rosgraph_msgs.msg import Clock
    ref = Clock(clock=ns_to_stamp(stamp))
    raw = fast_io.encode_clock(stamp)
    assert raw == serialize_message(ref)
    assert deserialize_message(raw, Clock) == ref and fast_io.read_clock(raw) == stamp


def test_clock_writer_falls_back_to_message_objects_when_disabled(monkeypatch):
    from rosgraph_msgs.msg import Clock
    monkeypatch.setattr(fast_io, '_ENABLED', False)
    msg = fast_io.clock_writer()(1_500_000_000)
    assert isinstance(msg, Clock) and (msg.clock.sec, msg.clock.nanosec) == (1, 500_000_000)
    monkeypatch.setattr(fast_io, '_ENABLED', True)
    assert fast_io.clock_writer()(1_500_000_000) == fast_io.encode_clock(1_500_000_000)


def test_publish_function_sends_the_same_bytes(monkeypatch):
    """Publish with the handle's publish_raw when enabled, `publish` when disabled.

    publish_raw is what Publisher.publish calls for bytes; a node binds the function once
    (`LoopNode.bind_publish`).
    """
    import time

    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    ctx = rclpy.context.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node('publish_function_test', context=ctx)
        pub = node.create_publisher(JointState, 'pf_topic', 10)
        got = []
        node.create_subscription(JointState, 'pf_topic', got.append, 10, raw=True)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        end = time.monotonic() + 10.0
        while pub.get_subscription_count() < 1 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        monkeypatch.setattr(fast_io, '_ENABLED', True)
        send = fast_io.publish_function(pub)
        assert send == pub.handle.publish_raw
        data = [fast_io.writer(('x1', 'x3'))(k, [0.5 * k, -1.0]) for k in range(3)]
        for d in data:
            send(d)
        while len(got) < 3 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        assert got == data
        monkeypatch.setattr(fast_io, '_ENABLED', False)
        assert fast_io.publish_function(pub) == pub.publish
        monkeypatch.setattr(fast_io, '_ENABLED', True)
        pub.publish = got.append            # no hook: what was bound goes on publishing raw
        assert fast_io.publish_function(pub) == pub.handle.publish_raw
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


# ----------------------------------------------------------------------------- latency
def test_latency_stats_percentiles_and_constant_memory():
    st = LatencyStats(max_us=1000)
    size = st.bins.nbytes
    for us in range(1, 101):                     # 1..100 µs
        st.add(us * 1000 - 1)
    st.add(5_000_000)                            # 5 s: overflow bin
    s = st.summary()
    assert s['count'] == 101 and s['p50_us'] == 51.0 and s['p99_us'] == 100.0
    assert s['max_us'] == 5_000_000 / 1000 and st.percentile_us(100) == 5000.0
    assert st.bins.nbytes == size
    assert LatencyStats().summary()['p50_us'] is None


def test_latency_percentiles_equal_the_ranked_samples():
    """Each percentile is the 1 µs bin edge above the ceil(q·n)-th smallest sample.

    Capped by the max, with or without overflow: the histogram summed only up to the max bin.
    """
    rng = np.random.default_rng(4)
    for overflow in (False, True):
        st = LatencyStats(max_us=3000)
        ns = rng.gamma(2.0, 300_000.0, 5000).astype(np.int64)
        if overflow:
            ns[:7] = 4_000_000_000 + np.arange(7)
        for v in ns:
            st.add(int(v))
        srt = np.sort(ns)
        for q in (1, 50, 90, 99, 99.9, 100):
            x = srt[max(1, math.ceil(q / 100 * srt.size)) - 1]
            want = srt[-1] / 1000 if x // 1000 >= 3000 else min(x // 1000 + 1.0, srt[-1] / 1000)
            assert st.percentile_us(q) == want, (overflow, q)


def test_throttled_log_checks_its_throttle_before_rclpy():
    """ThrottledLog: at most one message per key and period reaches the logger.

    A suppressed one never calls it (rclpy looks up the caller's frame first, ms with numba
    loaded); the three severities through one object are three call sites, which rclpy
    requires.
    """
    import rclpy.logging

    from mems_control.ros.ros_io import ThrottledLog

    class Recorder:
        def __init__(self):
            self.calls = []

        def __getattr__(self, level):
            return lambda message: self.calls.append((level, message))

    rec = Recorder()
    log = ThrottledLog(rec)
    sent = [log('warning', 'a', f'a{i}', period=60.0) for i in range(5)]
    assert sent == [True, False, False, False, False]
    assert log('error', 'b', 'b0', period=60.0) and log('info', 'c', 'c0', period=0.0)
    assert log('info', 'c', 'c1', period=0.0)
    assert rec.calls == [('warning', 'a0'), ('error', 'b0'), ('info', 'c0'), ('info', 'c1')]
    real = ThrottledLog(rclpy.logging.get_logger('throttled_log_test'))
    for i, level in enumerate(('warning', 'info', 'error', 'info', 'warning')):
        assert real(level, f'k{i}', f'{level} {i}', period=60.0)
