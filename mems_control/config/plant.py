"""The plant's parameter schema and the simulator built from its values."""
from mems_control.config.models import loop_io_specs, model_from_values, model_param_specs
from mems_control.config.schema import Param
from mems_sim.jit import load_kernels
from mems_sim.models import MODELS
from mems_sim.simulator import PlantSimulator


# The sampling of each device: its initial state, period Ts and RK4 sub-steps, and the
# realtime rate 1/Ts (the microactuator's electrical and mechanical time scales need Ts = 1e-3).
DEVICE_SAMPLING = {
    'vdp_duffing': {'initial_state': [1.0, 0.0, 0.5, 0.0], 'dt': 0.01, 'substeps': 10,
                    'rate': 100.0},
    'microactuator': {'initial_state': [0.0, 0.0, 0.0], 'dt': 1e-3, 'substeps': 2,
                      'rate': 1000.0},
}


def plant_params(model_name):
    """Return the plant's parameter specs for `model_name` (its model parameters included)."""
    cls = MODELS[model_name]
    s = DEVICE_SAMPLING[model_name]
    return [
        *model_param_specs(model_name),
        # read-only: the estimator propagates its own Ts and sub-steps (read-only there), so
        # a runtime change here could not be carried to it; set both at start-up
        Param('dt', s['dt'], 'Sampling period Ts (normalized time); equal to the '
              "estimator's dt.", lo=0.0, lo_open=True, hi=10.0, read_only=True),
        Param('substeps', s['substeps'], 'RK4 sub-steps per sampling period.', 'int', lo=1,
              hi=100000, read_only=True),
        Param('measured', list(cls.default_measured), 'Measured state variables.', 'str_list',
              read_only=True),
        Param('initial_state', s['initial_state'], 'Initial state.', 'float_list',
              read_only=True),
        Param('sigma_w', 0.0, 'Std of the process disturbance force (held per period).', lo=0.0),
        Param('sigma_v', 0.0, 'Std of the measurement noise.', lo=0.0),
        Param('dropout', 0.0, 'Probability that a measurement is lost.', lo=0.0, hi=0.99),
        Param('disturbance_bias', [0.0] * cls.n, 'Constant disturbance force per state.',
              'float_list'),
        Param('seed', 0, 'Seed of the disturbance and noise generator.', 'int', lo=0,
              hi=2 ** 31 - 1, read_only=True),
        Param('mode', 'lockstep', 'Timing mode.', 'str', choices=('lockstep', 'realtime'),
              read_only=True),
        Param('rate', s['rate'], 'Wall-clock sample rate in realtime mode (Hz).', lo=0.0,
              lo_open=True, hi=20000.0, read_only=True),
        Param('duration', 0.0, 'Simulated time to run (0: unlimited).', lo=0.0),
        Param('lockstep_timeout', 1.0, 'Lockstep: wall seconds to wait for a command.',
              lo=0.0, lo_open=True, hi=3600.0),
        Param('hold_warn_periods', 3, 'Report `holding` (WARN) after more than this many '
              'samples without a command.', 'int', lo=0, hi=1_000_000),
        Param('wait_for_recorder', '', 'Do not start before this node (a name in the '
              "plant's namespace, e.g. recorder, or fully qualified) subscribes every loop "
              "topic and the plant's publishers have matched it: with mems_recorder (it takes "
              "clock last) a recording from sample 0 ('': do not wait).", 'str',
              read_only=True),
        Param('start_delay', 0.2, 'Wall seconds to wait after the topics connect.', lo=0.0,
              hi=60.0, read_only=True),
        *loop_io_specs(),
        Param('stats_file', '', 'If set: write a JSON timing summary (rate, ticks answered in '
              'time, sense-to-actuate latency) to this path when the node is destroyed.',
              'str', read_only=True),
    ]


def plant_model(model_name, v):
    """Return the model of a candidate set of plant values, its disturbance_bias checked."""
    model = model_from_values(model_name, v)
    if len(v['disturbance_bias']) != model.n:
        raise ValueError(f'disturbance_bias needs {model.n} values, got '
                         f'{len(v["disturbance_bias"])}')
    return model


def simulator_from_values(model_name, v):
    """Return the `PlantSimulator` of a full set of plant values (ValueError if invalid).

    The node builds it so at start-up, and so does `mems run --offline`; then the compiled
    kernels are loaded (`load_kernels`), so that no tick pays it.
    """
    model = plant_model(model_name, v)
    sim = PlantSimulator(model, v['initial_state'], v['dt'], v['substeps'], v['measured'],
                         v['sigma_w'], v['sigma_v'], v['dropout'], v['seed'],
                         v['disturbance_bias'])
    load_kernels()
    return sim
