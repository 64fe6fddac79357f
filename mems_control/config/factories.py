"""The composition root of the loop: plant, estimator and controller from a merged scenario.

Each node's values are resolved as the node declares them (`schema.resolve_values`): the
sections rcl gives the node (`files.node_parameters`: its own section and the wildcard ones
such as ``/**``) over the declared defaults, checked as the nodes check them. The objects are
built by the same factories the nodes call at start-up (`*_from_values`), so the offline loop
and a lockstep run through the topics compute the same thing.

A node given a name it does not declare refuses it when the name comes from its own section;
from a wildcard section it ignores it (the ``/**`` section of a scenario holds what several
nodes share). A ROS node cannot tell where a value came from: it refuses names that are no
loop node's parameter (`loop_parameter_names`).
"""
import functools

from mems_control.config import controller as cn, estimator as en
from mems_control.config.files import node_parameters
from mems_control.config.plant import plant_params, simulator_from_values
from mems_control.config.schema import ConfigError, resolve_values
from mems_sim.jit import load_kernels
from mems_sim.models import MODELS

LOOP_NODES = ('plant', 'estimator', 'controller')
DEFAULT_MODEL = 'vdp_duffing'


def node_specs(node, model_name, given):
    """Return the parameter specs of loop node `node` for the model and `given` method."""
    if node == 'plant':
        return plant_params(model_name)
    if node == 'estimator':
        method = en.check_method(model_name, given.get('method', en.DEFAULT_METHOD))
        return en.estimator_params(model_name, method)
    method = cn.check_method(model_name, given.get('method', cn.DEFAULT_METHOD))
    return cn.controller_specs(model_name, method)


def all_specs():
    """Yield every loop node's parameter specs, over all models and methods."""
    for model_name in MODELS:
        yield from plant_params(model_name)
        for method in en.methods(model_name):
            yield from en.estimator_params(model_name, method)
        for method in cn.methods(model_name):
            yield from cn.controller_specs(model_name, method)


@functools.lru_cache(maxsize=None)
def loop_parameter_names():
    """Return every parameter name of a loop node, over all models and methods."""
    return frozenset(p.name for p in all_specs())


@functools.lru_cache(maxsize=None)
def loop_parameter_specs():
    """Return {name: Param} of every loop node's parameters, over all models and methods.

    A name has one kind wherever it is declared (test_config_types checks it), so the spec
    tells a value's type without knowing the node's model or method.
    """
    return {p.name: p for p in all_specs()}


def loop_values(params, namespace='/'):
    """Return {node: values} of the three loop nodes in `namespace`.

    The values are resolved from the merged parameter dict `params` as each node declares
    them; ConfigError where the nodes refuse.
    """
    given = {node: node_parameters(params, node, namespace) for node in LOOP_NODES}
    model_name = given['plant'][0].get('model', DEFAULT_MODEL)
    if model_name not in MODELS:
        raise ConfigError(f'unknown model {model_name!r}: expected one of {sorted(MODELS)}')
    for node, (values, _) in given.items():      # as each node reads its `model`
        if values.get('model', DEFAULT_MODEL) != model_name:
            raise ConfigError(f'node {node!r} has model {values.get("model")!r}, the plant '
                              f'{model_name!r}')
    return {node: resolve_values(node_specs(node, model_name, values), values, node, own)
            for node, (values, own) in given.items()}


def load_loop_kernels():
    """Import the modules of every kernel the loop's objects use and load them all.

    A node process calls it before it takes SIGINT/SIGTERM over: a first start compiles
    here (~30 s), where a signal still ends the process at once (the builders' own
    `load_kernels` then finds them loaded).
    """
    import mems_control.numerics.estimators.hinf_kf  # noqa: F401  (imported lazily elsewhere)
    load_kernels()


def checked_values(params, namespace='/'):
    """Return `loop_values`, the weights' sizes checked too: every refusal that builds nothing."""
    v = loop_values(params, namespace)
    _build('controller', cn.check_weights, v['plant']['model'], v)
    return v


def loop_objects(params, namespace='/'):
    """Return (PlantSimulator, estimator, controller, steps) of a merged parameter dict.

    `params` holds the sections of `tools.session.prepare_params`; ConfigError where a node
    refuses its values (the node's own message: a factory's ValueError, e.g. ρ below ρ_min),
    ValueError without a finite duration.
    """
    v = checked_values(params, namespace)
    model_name = v['plant']['model']
    sim = _build('plant', simulator_from_values, model_name, v)
    est = _build('estimator', en.estimator_from_values, model_name, v)
    ctrl = _build('controller', cn.controller_from_values, model_name, v)
    if hasattr(ctrl, 'attach'):       # the adaptive law reads the flat estimate in process
        ctrl.attach(est)
    if hasattr(ctrl, 'estimated'):    # through the topics the names must match exactly
        names = tuple(getattr(est, 'model', sim.model).state_names)
        if names != tuple(sim.model.state_names) + ctrl.estimated:
            raise ConfigError(f"invalid parameter for node 'controller': estimated "
                              f"{list(ctrl.estimated)} must be the estimate's extra entries "
                              f"{list(names[sim.model.n:])} (the estimator's estimated)")
    if not v['plant']['duration'] > 0:
        raise ValueError('an offline run needs a finite duration: set plant duration')
    return sim, est, ctrl, int(round(v['plant']['duration'] / v['plant']['dt']))


def _build(node, factory, model_name, values):
    """Return `factory(model_name, values[node])`; its ValueError as the node reports it."""
    try:
        return factory(model_name, values[node])
    except ValueError as exc:
        raise ConfigError(f'invalid parameter for node {node!r}: {exc}') from None
