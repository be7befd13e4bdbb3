"""The scenario: one typed tree (msgspec structs) loaded from TOML, overridable by dotted paths, validated once.

Structure, types and ranges are checked by msgspec while decoding, so an error names the field and the allowed
range (``robots[2].radius_m: expected float > 0.0, got -1.0``); then every float of the tree — fields, list items,
matrix entries, ``[controller_params]`` values — must be finite (:func:`check_finite`: msgspec's ranges let ``inf``
through, and ``nan`` fails no comparison a later check makes). Geometry that no single field can check — overlapping
robots, a robot inside an obstacle, a collision range outside (r_i + r_j, 2 r_s) — is checked right after, and the
safe-disc checks that need the channel map (``target starts outside the safe region``) happen when the run's
:class:`~commnav_swarm.environment.Environment` is built. Everything raises :class:`ScenarioError`.

Presets ``fig3``, ``fig4``, ``fig7``, ``fig8`` (TOML files in ``commnav_swarm/presets``) reproduce the paper's cases;
a file may start with ``extends = "fig3"`` (a preset name or a path relative to the file) and override only what
differs. Where the paper gives no number the defaults below say what was chosen and why.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal, get_args, get_origin, get_type_hints

import msgspec

from commnav_swarm.errors import UsageError
from commnav_swarm.presets import DEFAULT_PRESET, PRESETS

PositiveFloat = Annotated[float, msgspec.Meta(gt=0.0)]
NonNegativeFloat = Annotated[float, msgspec.Meta(ge=0.0)]
# A power level or gain in dB. ±300 dB (a ratio of 1e30) is far beyond any radio, yet keeps every power ratio the
# channel model forms (10^(x/10), and its square) a finite float.
Decibels = Annotated[float, msgspec.Meta(ge=-300.0, le=300.0)]
# One step of the run: the paper's loop runs at a fraction of a second; an hour per step is beyond any robot's
# control loop, and the bound keeps every time k·dt_s of a run (steps <= 1e7) a finite float.
MAX_DT_S = 3600.0
# The SNR maps are square grids covering the workspace at channel.map_resolution_m: 2048 cells a side (4.2 M cells,
# 34 MB per map; the presets use 240) is the largest a run may ask for.
MAX_MAP_CELLS_PER_SIDE = 2048
Point = tuple[float, float]
Matrix2 = tuple[tuple[float, float], tuple[float, float]]
Mode = Literal["centralized", "decentralized"]
"""Who calls the controller: the base for every robot whose uplink arrived, or each robot for itself."""
MAX_ROBOTS = 1024
"""The most robots a scenario holds (and so a swarm, its certificates and its access control)."""

# Aliases: one key that sets several fields at once, in a scenario file as in --set.
ALIASES: dict[str, tuple[str, ...]] = {
    "channel.rician_k": ("channel.rician_k_base", "channel.rician_k_robot"),
}


class ScenarioError(UsageError):
    """A scenario that cannot run; the message names the field (dotted path) and what was expected (exit code 2)."""


class _Struct(msgspec.Struct, forbid_unknown_fields=True, kw_only=True, frozen=True):
    pass


def doc(text: str) -> msgspec.Meta:
    """A field's description: in the scenario's JSON Schema (``commnav scenario schema``, an editor's hover text)
    and in the generated scenario reference of the documentation. The unit is in the field's name (``_m``, ``_db``)."""
    return msgspec.Meta(description=text)


class Workspace(_Struct, kw_only=True):
    """The spherical workspace W (Section II), centred on the origin."""

    radius_m: Annotated[PositiveFloat, doc("R of the workspace W (Section II).")] = 50.0


class Obstacle(_Struct, kw_only=True):
    """A disc obstacle: a body to avoid (Eq. 15) and a shadow on the signals that cross it."""

    center_m: Annotated[Point, doc("Centre of the disc.")]
    radius_m: Annotated[PositiveFloat, doc("Radius of the disc.")]
    attenuation_db: Annotated[
        float,
        msgspec.Meta(ge=0.0, le=300.0),
        doc(
            "Shadowing loss of a signal whose line of sight crosses the obstacle. 12 dB is typical of a concrete "
            'wall or a large metal body at 2.4 GHz; the paper only says obstacles "degrade" the signal.'
        ),
    ] = 12.0


class BaseStation(_Struct, kw_only=True):
    """The fixed base station that fuses the robots' measurements and sends the controls."""

    position_m: Annotated[Point, doc("q_b, the base station's position.")]


class RobotSpec(_Struct, kw_only=True):
    """One robot: where it starts and how big it is."""

    position_m: Annotated[Point, doc("q_j[0], the robot's start.")]
    radius_m: Annotated[PositiveFloat, doc("r_j, the robot's radius; the paper's figures use 2.0.")] = 2.0


class Trajectory(_Struct, kw_only=True):
    """How the true target moves: ``model`` follows Eq. 3; the others are scripted paths of time."""

    kind: Annotated[
        Literal["model", "static", "circle", "waypoints"],
        doc(
            "model: Eq. 3 (A, Q_m2); static: stays at its start; circle: around center_m; waypoints: from its "
            "start through waypoints_m at speed_m_s."
        ),
    ] = "circle"
    center_m: Annotated[Point, doc("Circle centre; the radius is ‖position − centre‖.")] = (0.0, 0.0)
    period_s: Annotated[float, doc("Circle period; negative turns clockwise; at least 2 dt_s in magnitude.")] = 600.0
    waypoints_m: Annotated[tuple[Point, ...], doc("The points kind = waypoints visits after its start, in order.")] = ()
    speed_m_s: Annotated[NonNegativeFloat, doc("Speed along the waypoints.")] = 0.05
    loop: Annotated[
        bool, doc("Waypoints: return to the start after the last point and go round again; else hold there.")
    ] = False


class Target(_Struct, kw_only=True):
    """The tracked target: its start, its process model (Eq. 3) and the filters' prior."""

    position_m: Annotated[Point, doc("x[0], the target's start.")]
    A: Annotated[
        Matrix2,
        doc(
            "A of Eq. 3's process model, x[k+1] = A x[k] + w, w ~ N(0, Q). The default is a random walk with a few "
            'centimetres of drift per step: "slow enough" (Section III) compared with the robots\' 0.5 m steps.'
        ),
    ] = ((1.0, 0.0), (0.0, 1.0))
    Q_m2: Annotated[Matrix2, doc("Q of Eq. 3, the process noise covariance; symmetric positive semi-definite.")] = (
        (4e-4, 0.0),
        (0.0, 4e-4),
    )
    trajectory: Annotated[Trajectory, doc("How the true target moves.")] = Trajectory()
    prior_position_m: Annotated[Point | None, doc("Centre of the filters' prior; the true start if not given.")] = None
    prior_std_m: Annotated[PositiveFloat, doc("Standard deviation of the filters' prior: a loose one.")] = 5.0


class Sensing(_Struct, kw_only=True):
    """Eq. 6 and 8: Ξ(r) = α (r − r_s)² + ε, cross-range variance λ Ξ."""

    alpha: Annotated[PositiveFloat, doc("α: 20 m off the sweet spot gives a 4.5 m range standard deviation.")] = 0.05
    epsilon_m2: Annotated[PositiveFloat, doc("ε: a 10 cm standard deviation at the sweet spot.")] = 0.01
    lambda_: Annotated[PositiveFloat, doc("λ: bearing is worse than range for sonar.")] = msgspec.field(
        default=4.0, name="lambda"
    )
    sweet_spot_radius_m: Annotated[PositiveFloat, doc("r_s, the sensing sweet spot's distance.")] = 10.0


class Learning(_Struct, kw_only=True):
    """``channel.knowledge = "learned"``: how the base learns its map (:mod:`commnav_swarm.model.learning`)."""

    prior_samples: Annotated[
        int,
        msgspec.Meta(ge=10, le=1_000_000),
        doc(
            "A-priori measurements (a site survey): positions uniform over the workspace, SNR of the true channel "
            "with its multipath. 200 is 0.4 % of the 45 000 half-metre cells of the presets' 60 m workspace; the "
            "fit needs a few samples per parameter and the variogram a few pairs per 1 m lag bin."
        ),
    ] = 200
    update_every: Annotated[
        int,
        msgspec.Meta(ge=1),
        doc(
            "The base refits, recomputes the safe disc and publishes its map every this many steps (25: every "
            "6.25 s at the default step), and also learns from every uplink in between."
        ),
    ] = 25
    confidence: Annotated[
        float,
        msgspec.Meta(ge=0.0, le=10.0),
        doc(
            "z of the safe region: the believed mean SNR less z kriging standard deviations must exceed γ_t. 1.0 is "
            '"safe with 84 % probability" where the map is uncertain; 0 plans with the predicted mean alone.'
        ),
    ] = 1.0
    max_samples: Annotated[
        int,
        msgspec.Meta(ge=16, le=4096),
        doc(
            "Bound on the aggregated samples the prediction (and each map message) carries: more are merged into "
            "coarser cells. 1024 samples make a map message of ~65 kB."
        ),
    ] = 1024
    censored: Annotated[
        bool, doc("Lost uplinks enter as censored observations (SNR below γ_t) at the robot's last known position.")
    ] = True


class Channel(_Struct, kw_only=True):
    """Eq. 9–10 and the receivers; see :mod:`commnav_swarm.model.channel`."""

    gamma0_db: Annotated[Decibels, doc("γ0 of base links: ~16 dB margin at 45 m with n_p = 3.86.")] = 80.0
    robot_gamma0_db: Annotated[Decibels, doc("γ0 of robot–robot links: robots carry smaller radios.")] = 70.0
    path_loss_exponent: Annotated[PositiveFloat, doc("n_p, measured indoors.")] = 3.86
    reference_distance_m: Annotated[PositiveFloat, doc("d0: Eq. 10 holds beyond the antenna's near field.")] = 1.0
    shadowing_sigma_db: Annotated[
        NonNegativeFloat, doc("σ of the correlated log-normal shadowing field (measured indoors).")
    ] = 3.2
    decorrelation_distance_m: Annotated[
        PositiveFloat, doc("Decorrelation distance of the shadowing field (measured indoors).")
    ] = 3.09
    rician_k_base: Annotated[
        NonNegativeFloat, doc("K_b, the Rician K-factor of base links (measured indoors); rician_k sets both.")
    ] = 14.56
    rician_k_robot: Annotated[NonNegativeFloat, doc("The Rician K-factor of robot–robot links.")] = 14.56
    nlos_k: Annotated[
        NonNegativeFloat | None,
        doc(
            "K of every link (base or robot–robot, any multipath model) whose straight line between its ends "
            "crosses an obstacle: a blocked direct path leaves mostly diffuse power, closer to Rayleigh (0). Unset "
            "(the default) keeps the simplification that a link has the same K in an obstacle's shadow as in line "
            "of sight (rician_k_base / rician_k_robot)."
        ),
    ] = None
    multipath: Annotated[
        str,
        msgspec.Meta(min_length=1),
        doc(
            "How the Rician gain varies: none, static_field (one value per map cell, fixed), per_packet (a fresh "
            "draw per packet) or sum_of_sinusoids (a Clarke/Jakes field of position and time) — the built-ins of "
            "commnav_swarm.model.channel.MULTIPATH_MODELS —, a name an installed package registers "
            '(commnav_swarm.plugins), or a user\'s "package.module:attr" / "path/to/file.py:attr": a class built '
            "with no arguments whose instances satisfy commnav_swarm.model.channel.MultipathModel."
        ),
    ] = "none"
    receiver: Annotated[
        str,
        msgspec.Meta(min_length=1),
        doc(
            "What a receiver does with a packet: threshold keeps it iff its SNR exceeds γ_t (γ_r); noise keeps it "
            "down to noise_floor_db, its measurement content noisy with per-axis variance "
            "σ_c² = noise_variance_at_0db_m2 / 10^(SNR_dB/10). γ_t and γ_r still bound the region the robots plan "
            "to stay in (Eq. 11): below them a measurement is kept but worth little. Or a name an installed "
            'package registers, or a user\'s "package.module:attr" / "path/to/file.py:attr": a class built with '
            "the channel's parameters whose instances satisfy commnav_swarm.model.channel.ReceiverModel."
        ),
    ] = "threshold"
    noise_floor_db: Annotated[
        Decibels,
        doc("γ_f: below it a noise receiver cannot detect a packet at all (0 dB: signal as strong as the noise)."),
    ] = 0.0
    noise_variance_at_0db_m2: Annotated[
        PositiveFloat,
        doc(
            "c: σ_c² at 0 dB. 10 m² gives σ_c = 1 m at γ_t = 10 dB and 0.1 m (the sensing noise at the sweet spot) "
            "at 30 dB."
        ),
    ] = 10.0
    carrier_hz: Annotated[
        PositiveFloat,
        doc(
            "f_c (sum_of_sinusoids only): sets the wavelength λ = c/f_c, hence how fast the field decorrelates with "
            "distance, J0(2πd/λ). The paper gives no carrier; 2.4 GHz (λ = 12.5 cm) is the band of common indoor "
            "robot radios (Wi-Fi, IEEE 802.15.4)."
        ),
    ] = 2.4e9
    doppler_hz: Annotated[
        NonNegativeFloat,
        doc(
            "f_D (sum_of_sinusoids only): the largest Doppler shift of moving scatterers (people, doors); 0 is a "
            "field that is static in time, so only the robots' own motion changes their fades. People walking at "
            "1 m/s give ~8 Hz at 2.4 GHz."
        ),
    ] = 0.0
    scatterers: Annotated[
        int,
        msgspec.Meta(ge=1, le=4096),
        doc(
            "M (sum_of_sinusoids only): plane waves in the diffuse sum. With 32 equal-power waves the power "
            "statistics are within 1/M of a Gaussian field's (Var g is (2K + 1 − 1/M)/(K + 1)² instead of "
            "(2K + 1)/(K + 1)²); the cost grows linearly with M."
        ),
    ] = 32
    base_threshold_db: Annotated[
        Decibels, doc("γ_t: roughly the SNR a robust QPSK link needs for error-free packets.")
    ] = 10.0
    robot_threshold_db: Annotated[Decibels, doc("γ_r, the threshold of robot–robot links.")] = 10.0
    knowledge: Annotated[
        Literal["exact", "no_multipath", "learned"],
        doc(
            "The map the nodes plan with: exact (the true map, multipath sampled at the cell centres), "
            "no_multipath (path loss and obstacle losses only: the paper's noisy map; the random shadowing field "
            "is unknown to it too) or learned (fitted and kriged from measurements by the base, see "
            "channel.learning and commnav_swarm.model.learning)."
        ),
    ] = "exact"
    map_resolution_m: Annotated[
        PositiveFloat,
        doc("SNR-map cell: below the 3.09 m shadowing decorrelation distance; at most 2048 cells a side."),
    ] = 0.5
    learning: Annotated[Learning, doc('How the base learns its map when knowledge = "learned".')] = Learning()


class Navigation(_Struct, kw_only=True):
    """Eq. 14–16 and the control law; see :mod:`commnav_swarm.model.navigation`."""

    kappa: Annotated[
        PositiveFloat,
        doc(
            "κ of Eq. 16. Far from the goal the descent direction weighs κ ∇log J against ∇log β, so κ must "
            "outweigh the O(1/distance) repulsion of every pair; with κ below ~10 four robots first scatter before "
            "converging, at 30 they go straight to the sweet spot (the paper notes performance improves as κ grows)."
        ),
    ] = 30.0
    a: Annotated[PositiveFloat, doc("a of Eq. 15 [1/m].")] = 1.0
    collision_range_m: Annotated[PositiveFloat, doc("d_ij of Eq. 15; must lie in (r_i + r_j, 2 r_s).")] = 6.0
    gain: Annotated[PositiveFloat, doc("μ₀ of the gain-scheduled law u = −μ₀ (∇J − (J/κ)∇log β).")] = 0.2
    max_step_m: Annotated[PositiveFloat, doc("The longest step a robot makes: 2 m/s at the default 0.25 s step.")] = 0.5
    partial_ring_ok: Annotated[
        bool,
        doc(
            "The paper assumes the sweet-spot ring stays in the safe region; a scenario whose ring (around the "
            "target's whole path) leaves the safe disc is rejected unless this is set, and then the summary says "
            "the disc cuts it."
        ),
    ] = False
    search_step_m: Annotated[PositiveFloat, doc("Random-search step length.")] = 0.5


class Scenario(_Struct, kw_only=True):
    """One run's whole setting: the bodies, the target, the sensing, the channel, the navigation and the run."""

    name: Annotated[
        str,
        doc(
            "What the run is called: the summary's \"scenario\", the recording's metadata (commnav.scenario_name) and "
            "the default recording name of `commnav up` (runs/<name>-seed<seed>-<time>.mcap). A preset's name is the "
            "preset's."
        ),
    ] = "custom"
    controller: Annotated[
        str,
        msgspec.Meta(min_length=1),
        doc(
            'Who decides the robots\' steps: "paper-nf" (Eq. 16–18), "nf-no-comm", "cbf-connectivity", a name an '
            'installed package registers, or a user\'s "package.module:attr" / "path/to/file.py:attr" (a plain '
            "function, or a class built with no arguments; see commnav_swarm.control)."
        ),
    ] = "paper-nf"
    controller_params: Annotated[
        dict[str, Any], doc("Parameters for the controller, overlaid on the [navigation] table (obs.params).")
    ] = msgspec.field(default_factory=dict)
    mode: Annotated[
        Mode,
        doc("centralized: the base plans for every robot; decentralized: each robot plans and fuses for itself."),
    ] = "centralized"
    steps: Annotated[int, msgspec.Meta(ge=1, le=10_000_000), doc("Steps of the run.")] = 300
    dt_s: Annotated[float, msgspec.Meta(gt=0.0, le=MAX_DT_S), doc("Length of one step.")] = 0.25
    seed: Annotated[int, msgspec.Meta(ge=0, le=2**63 - 1), doc("Seed of every random draw of the run.")] = 0
    workspace: Annotated[Workspace, doc("The workspace W.")] = Workspace()
    base: Annotated[BaseStation, doc("The base station.")]
    obstacles: Annotated[tuple[Obstacle, ...], doc("Disjoint disc obstacles.")] = ()
    robots: Annotated[
        tuple[RobotSpec, ...],
        msgspec.Meta(min_length=1, max_length=MAX_ROBOTS),
        doc("The robots; robot j is the j-th entry."),
    ]
    target: Annotated[Target, doc("The tracked target.")]
    sensing: Annotated[Sensing, doc("The range-bearing sensor (Eq. 6 and 8).")] = Sensing()
    channel: Annotated[Channel, doc("The wireless channel and the map the nodes plan with.")] = Channel()
    navigation: Annotated[Navigation, doc("The navigation function and the control law.")] = Navigation()


# --- loading ------------------------------------------------------------------------------------------------


def load(source: str | Path = DEFAULT_PRESET, overrides: list[str] | tuple[str, ...] = ()) -> Scenario:
    """Load a preset name or TOML path, apply ``dotted.path=value`` overrides, validate, and return it."""
    written: dict[str, str] = {}  # field set by an alias in a file → the alias, to name it as the user wrote it
    raw = _read_tree(source, (), written)
    for item in overrides:
        _apply_override(raw, item)
    _anchor_files(raw, Path.cwd())
    try:
        return from_builtins(raw)
    except ScenarioError as exc:
        message = _blame(str(exc), overrides)
        raise ScenarioError(message if message != str(exc) else _as_written(message, written)) from None


def _dotted(path: str) -> str:
    """``robots[2].radius_m`` and ``robots.2.radius_m`` alike → ``robots.2.radius_m``."""
    return path.replace("[", ".").replace("]", "").strip(".")


def override_fields(path: str) -> tuple[str, ...]:
    """The fields an override of ``path`` sets, as dotted paths (``robots.2.radius_m``): an alias sets several."""
    return tuple(map(_dotted, ALIASES.get(path.strip(), (path.strip(),))))


def same_field(a: str, b: str) -> bool:
    """Whether overrides of the dotted paths ``a`` and ``b`` set a common field (equal, or one holds the other)."""
    return any(
        x == y or x.startswith(y + ".") or y.startswith(x + ".") for x in override_fields(a) for y in override_fields(b)
    )


def _blame(message: str, overrides: list[str] | tuple[str, ...]) -> str:
    """Name the ``--set`` item (as the user typed it) that a field error comes from, if one does."""
    where, _, text = message.partition(": ")
    path = "" if where == "scenario" else _dotted(where)
    unknown = re.fullmatch(r"Object contains unknown field (\S+)", text)
    if unknown:
        path = f"{path}.{unknown.group(1)}".strip(".")
        text = f"{path} is not a scenario field"
    for item in reversed(overrides):  # the last override of a field is the one that counts
        typed = item.partition("=")[0].strip()
        for target in map(_dotted, ALIASES.get(typed, (typed,))):
            if not path:
                continue
            if target == path or target.startswith(path + "."):
                return f"override {item!r}: {text if unknown else f'{typed}: {text}'}"
            if path.startswith(target + "."):  # an item of the list or matrix the override set
                return f"override {item!r}: {text if unknown else f'{where}: {text}'}"
    return message


def _as_written(message: str, written: dict[str, str]) -> str:
    """A field error about a field a scenario file set through an alias names the alias, as the file has it."""
    where, sep, text = message.partition(": ")
    alias = written.get(_dotted(where))
    return f"{alias}{sep}{text}" if sep and alias and alias != _dotted(where) else message


def from_builtins(raw: dict[str, Any]) -> Scenario:
    """Decode and validate a plain dict (as from TOML or JSON) into a Scenario."""
    try:
        scn = msgspec.convert(raw, Scenario)
    except msgspec.ValidationError as exc:
        raise ScenarioError(_readable(str(exc), raw)) from None
    check_finite(scn)
    check_channel_models(scn)
    check_geometry(scn)
    return scn


CHANNEL_MODEL_FIELDS: dict[str, Literal["multipath", "receivers"]] = {
    "channel.multipath": "multipath",
    "channel.receiver": "receivers",
}
"""The scenario fields that name a channel model → the kind of plugin they name (:mod:`commnav_swarm.plugins`)."""


def check_channel_models(scn: Scenario) -> None:
    """Raise ScenarioError if ``channel.multipath`` or ``channel.receiver`` names no model: neither a built-in, nor a
    name an installed package registers, nor ``where:attr``. Only a name that is not a built-in reads the entry
    points; a ``where:attr`` is imported (and any problem with it reported) when the run's channel is built."""
    from commnav_swarm import plugins

    for field, kind in CHANNEL_MODEL_FIELDS.items():
        why = plugins.unknown_name(kind, getattr(scn.channel, field.rpartition(".")[2]))
        if why is not None:
            raise ScenarioError(f"{field}: {why}")


def check_finite(scn: Scenario) -> None:
    """Raise ScenarioError naming the first float anywhere in the scenario — a field, a list item, a matrix entry,
    a ``[controller_params]`` value — that is ``inf`` or ``nan``, by its dotted path (``target.A[0][0]``).

    One walk over the whole tree rather than a check per field: msgspec's ranges let ``inf`` through (and a field
    without a range takes ``nan``), and a non-finite number fails no later comparison — it only turns the run into
    silent nonsense (no packet delivered, a null RMSE) or an error blamed on another field."""
    bad = _first_non_finite(to_builtins(scn), "")
    if bad is not None:
        where, value = bad
        raise ScenarioError(f"{where}: expected a finite number, got {value!r}")


def _first_non_finite(node: Any, where: str) -> tuple[str, float] | None:
    if isinstance(node, float):
        return None if math.isfinite(node) else (where, node)
    if isinstance(node, dict):
        items: Any = ((f"{where}.{key}" if where else str(key), value) for key, value in node.items())
    elif isinstance(node, list | tuple):
        items = ((f"{where}[{i}]", value) for i, value in enumerate(node))
    else:
        return None
    for path, value in items:
        bad = _first_non_finite(value, path)
        if bad is not None:
            return bad
    return None


def to_builtins(scn: Scenario) -> dict[str, Any]:
    """The scenario as plain data (TOML/JSON-ready); ``from_builtins(to_builtins(s)) == s``."""
    return msgspec.to_builtins(scn)


def to_json(scn: Scenario) -> bytes:
    return msgspec.json.encode(scn)


def to_toml(scn: Scenario) -> str:
    """The scenario as a TOML file that loads back to it: every field, with tables, arrays of tables (``[[robots]]``)
    and inline arrays. ``None`` has no TOML value and is left out (``target.prior_position_m``, whose default it is)."""
    return "\n".join(_toml_table(to_builtins(scn), ())).lstrip("\n") + "\n"


def _toml_table(tree: dict[str, Any], prefix: tuple[str, ...]) -> list[str]:
    """The lines of one TOML table: its plain keys, then its tables and arrays of tables (under their full path)."""
    lines: list[str] = []
    tables: list[tuple[str, Any]] = []
    for key, value in tree.items():
        if value is None:
            continue
        if isinstance(value, dict) or (
            isinstance(value, list | tuple) and value and all(isinstance(v, dict) for v in value)
        ):
            tables.append((key, value))
        else:
            lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    for key, value in tables:
        path = (*prefix, key)
        header = ".".join(map(_toml_key, path))
        for item in [value] if isinstance(value, dict) else value:
            lines += ["", f"[{header}]" if isinstance(value, dict) else f"[[{header}]]", *_toml_table(item, path)]
    return lines


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key, ensure_ascii=False)


def _toml_value(value: Any) -> str:
    """One TOML value; a JSON string is a valid TOML basic string, and ``repr`` of a finite float a TOML float."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(map(_toml_value, value)) + "]"
    if isinstance(value, dict):
        items = ", ".join(f"{_toml_key(k)} = {_toml_value(v)}" for k, v in value.items() if v is not None)
        return "{ " + items + " }" if items else "{}"
    raise ScenarioError(f"{value!r} has no TOML form (TOML has no null): show the scenario with --json")


def json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of a scenario file: every field with its type, range, default and description,
    for an editor to validate and complete scenario files (``commnav scenario schema``).

    A file without ``extends`` must be a whole scenario. A file with it holds only what differs from its parent, so
    nothing is required of the tables it merges into its parent's (a list such as ``robots`` replaces the parent's
    and must be whole). The aliases (``channel.rician_k``) are allowed beside the fields they set. The schema checks
    what one field can; what needs several (bodies that overlap, the safe disc) is checked by :func:`load`."""
    from commnav_swarm.protocol.messages import JSON_SCHEMA_DIALECT

    defs: dict[str, Any] = msgspec.json.schema(Scenario)["$defs"]
    for alias, targets in ALIASES.items():
        *tables, key = alias.split(".")
        table = defs[_schema_def(defs, tables)]
        field = {k: v for k, v in table["properties"][targets[0].rsplit(".", 1)[1]].items() if k != "default"}
        field["description"] = f"Sets {' and '.join(targets)} at once (give it or them, not both)."
        table["properties"][key] = field
    _channel_model_choices(defs)
    extending = _extending_def(defs, "Scenario", defs)
    defs[extending]["properties"]["extends"] = {
        "type": "string",
        "description": "A preset name or a scenario file (relative to this one) whose values this file overrides.",
    }
    defs[extending]["required"] = ["extends"]
    return {
        "$schema": JSON_SCHEMA_DIALECT,
        "title": "commnav-swarm scenario",
        "description": Scenario.__doc__,
        "$defs": defs,
        "if": {"type": "object", "required": ["extends"]},
        "then": {"$ref": f"#/$defs/{extending}"},
        "else": {"$ref": "#/$defs/Scenario"},
    }


def _channel_model_choices(defs: dict[str, Any]) -> None:
    """``channel.multipath`` and ``channel.receiver`` in the schema: one of the registered names (built-ins and
    installed plugins, read now) or a ``where:attr`` spec, so an editor offers the names and accepts a user's model."""
    from commnav_swarm import plugins

    for field, kind in CHANNEL_MODEL_FIELDS.items():
        *tables, key = field.split(".")
        prop = defs[_schema_def(defs, tables)]["properties"][key]
        choices = [{"enum": plugins.names(kind)}, {"type": "string", "pattern": "^.+:[^:]+$"}]
        prop.update(type="string", anyOf=choices)
        prop.pop("minLength", None)


def _schema_def(defs: dict[str, Any], tables: list[str]) -> str:
    """The name of the schema definition of the table at a path of table names from the scenario's root."""
    name = "Scenario"
    for part in tables:
        name = defs[name]["properties"][part]["$ref"].rsplit("/", 1)[1]
    return name


def _extending_def(defs: dict[str, Any], name: str, out: dict[str, Any]) -> str:
    """A copy of definition ``name`` for a file that extends another: none of its fields is required, nor those of
    the tables it holds (they are merged into the parent's); the items of its arrays are left whole."""
    partial = f"{name}Extending"
    if partial not in out:
        table = {k: v for k, v in defs[name].items() if k != "required"}
        out[partial] = table
        table["title"] = f"{defs[name].get('title', name)} (in a file that extends another)"
        table["properties"] = {
            key: {**field, "$ref": f"#/$defs/{_extending_def(defs, field['$ref'].rsplit('/', 1)[1], out)}"}
            if "$ref" in field
            else field
            for key, field in defs[name]["properties"].items()
        }
    return partial


def from_json(data: bytes) -> Scenario:
    try:
        return from_builtins(msgspec.json.decode(data))
    except msgspec.DecodeError as exc:
        raise ScenarioError(f"scenario JSON: {exc}") from None


def _read_tree(source: str | Path, seen: tuple[str, ...], written: dict[str, str]) -> dict[str, Any]:
    """The merged tree of ``source`` and the files it extends; ``written`` gets, for each field an alias can set,
    the name the nearest file set it by (the alias, or the field itself)."""
    text, origin = _source_text(source)
    if origin in seen:
        raise ScenarioError(f"scenario {origin}: 'extends' forms a cycle through {' -> '.join(seen)}")
    if origin.endswith(".json"):  # a fully resolved scenario, as `commnav up` hands it to its nodes
        try:
            return msgspec.json.decode(text)
        except msgspec.DecodeError as exc:
            raise ScenarioError(f"scenario {origin}: not valid JSON: {exc}") from None
    try:
        tree = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario {origin}: not valid TOML: {exc}") from None
    _anchor_files(tree, Path(origin).parent if origin not in PRESETS else Path.cwd())
    mine = _expand_aliases(tree, origin)
    parent = tree.pop("extends", None)
    if parent is None:
        written.update(mine)
        return tree
    if not isinstance(parent, str):
        raise ScenarioError(f"scenario {origin}: 'extends' must be a preset name or a path")
    # A preset name, or a path relative to the extending file.
    parent_source: str | Path = parent if parent in PRESETS else Path(origin).parent / parent
    merged = _merge(_read_tree(parent_source, (*seen, origin), written), tree)
    written.update(mine)  # this file's settings win over its parent's
    return merged


def _expand_aliases(tree: dict[str, Any], origin: str) -> dict[str, str]:
    """Replace each alias a scenario file uses (:data:`ALIASES`) by the fields it sets, as ``--set`` does; return
    field → the name this file set it by. An alias and one of its fields in one file contradict each other."""
    names: dict[str, str] = {}
    for alias, targets in ALIASES.items():
        for target in targets:
            if _find(tree, target) is not None:
                names[target] = target
        found = _find(tree, alias)
        if found is None:
            continue
        table, key = found
        value = table.pop(key)
        if any(names.get(t) == t for t in targets):
            raise ScenarioError(
                f"scenario {origin}: {alias} sets {' and '.join(targets)}: give {alias} or them, not both"
            )
        for target in targets:
            _set_path(tree, target, value, f"{alias}={value!r}")
            names[target] = alias
    return names


def _find(tree: dict[str, Any], dotted: str) -> tuple[dict[str, Any], str] | None:
    """(table, key) of a dotted path of tables that a tree holds, else None."""
    *tables, key = dotted.split(".")
    node: Any = tree
    for part in tables:
        node = node.get(part) if isinstance(node, dict) else None
    return (node, key) if isinstance(node, dict) and key in node else None


FILE_SPEC_FIELDS = ("controller", *CHANNEL_MODEL_FIELDS)
"""The fields that may name a user's ``path/to/file.py:attr``."""


def _anchor_files(tree: dict[str, Any], folder: Path) -> None:
    """A ``file.py:attr`` named in a scenario file (a controller, a multipath model, a receiver) is found relative to
    that file (``--set`` ones: to the working directory); every node of a run then gets the same absolute path."""
    for field in FILE_SPEC_FIELDS:
        found = _find(tree, field)
        if found is None:
            continue
        table, key = found
        spec = table[key]
        if isinstance(spec, str) and ".py:" in spec:
            where, _, attr = spec.rpartition(":")
            if not Path(where).is_absolute():
                table[key] = f"{(folder / where).resolve()}:{attr}"


def _source_text(source: str | Path) -> tuple[str, str]:
    if isinstance(source, str) and source in PRESETS:
        return resources.files("commnav_swarm.presets").joinpath(f"{source}.toml").read_text("utf-8"), source
    path = Path(source)
    if not path.is_file():
        raise ScenarioError(f"scenario {source!s}: no such file, and not a preset (presets: {', '.join(PRESETS)})")
    try:
        return path.read_text("utf-8"), str(path)
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            f"scenario {source!s}: not a text file (byte {exc.start} is not UTF-8); a scenario is a TOML file"
        ) from None
    except OSError as exc:
        raise ScenarioError(f"scenario {source!s}: cannot read it ({exc.strerror or exc})") from None


def _merge(base: dict[str, Any], top: dict[str, Any]) -> dict[str, Any]:
    """Deep merge of tables; lists and values in ``top`` replace those in ``base``."""
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _apply_override(raw: dict[str, Any], item: str) -> None:
    """Apply one ``dotted.path=value``; the value is read as TOML (numbers, booleans, arrays) or else a string."""
    path, sep, text = item.partition("=")
    path = path.strip()
    if not sep or not path:
        raise ScenarioError(f"override {item!r}: expected dotted.path=value, e.g. channel.rician_k=2")
    try:
        value = tomllib.loads(f"v = {text.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = text.strip()
    for target in ALIASES.get(path, (path,)):
        _set_path(raw, target, value, item)


def _set_path(raw: dict[str, Any], path: str, value: Any, item: str) -> None:
    parts = path.replace("[", ".").replace("]", "").split(".")
    node: Any = raw
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        where = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            if not part.isdigit() or int(part) >= len(node):
                raise ScenarioError(f"override {item!r}: {where} is not an index of a list of {len(node)}")
            if last:
                node[int(part)] = value
            else:
                node = node[int(part)]
            continue
        if not isinstance(node, dict):
            raise ScenarioError(f"override {item!r}: {'.'.join(parts[:depth])} is not a table")
        if last:
            node[part] = value
        else:
            node = node.setdefault(part, {})


def _readable(msg: str, raw: Any = None) -> str:
    """Turn msgspec's "Expected `float` > 0.0 - at `$.robots[2].radius_m`" into "robots[2].radius_m: expected
    float > 0.0, got -1.0" (the value is looked up in ``raw``, the tree that was decoded)."""
    text, _, where = msg.partition(" - at `$")
    where = where.rstrip("`").lstrip(".")
    text = text.replace("Expected", "expected").replace("`", "")
    if text.startswith("Invalid enum value"):
        allowed = _allowed_values(where)
        if allowed:
            text = f"{text[len('Invalid enum value ') :]} is not one of {', '.join(map(repr, allowed))}"
    value = _value_at(raw, where) if where else None
    if isinstance(value, float) and not math.isfinite(value):
        text = f"expected a finite number, got {value!r}"  # as check_finite says it of a field without a range
    elif text.startswith("expected") and " got " not in text and isinstance(value, int | float):
        text = f"{text}, got {value!r}"
    return f"{where}: {text}" if where else f"scenario: {text}"


def _value_at(tree: Any, where: str) -> Any:
    """The item at a path like ``robots[2].radius_m`` of a plain tree, or None."""
    node = tree
    for part in re.findall(r"[^.\[\]]+", where):
        if isinstance(node, dict):
            node = node.get(part)
        elif isinstance(node, list | tuple) and part.isdigit() and int(part) < len(node):
            node = node[int(part)]
        else:
            return None
    return None if isinstance(node, bool) else node


def _allowed_values(path: str) -> tuple[Any, ...]:
    """The Literal choices of the field at a dotted path of the Scenario tree (list indices ignored)."""
    node: Any = Scenario
    for part in re.sub(r"\[\d+\]", "", path).split("."):
        hints = get_type_hints(node, include_extras=False) if isinstance(node, type) else {}
        field_name = {f.encode_name: f.name for f in msgspec.structs.fields(node)}.get(part, part) if hints else part
        node = hints.get(field_name)
        while get_origin(node) is tuple:
            node = get_args(node)[0]
        if node is None:
            return ()
    return get_args(node) if get_origin(node) is Literal else ()


# --- geometry checks that need more than one field -----------------------------------------------------------


def check_geometry(s: Scenario) -> None:
    """Raise ScenarioError for a scenario whose bodies overlap, leave the workspace or break Eq. 15's range."""
    R = s.workspace.radius_m
    for i, rb in enumerate(s.robots):
        if math.hypot(*rb.position_m) + rb.radius_m >= R:
            raise ScenarioError(f"robots[{i}] is not inside the workspace (radius {R} m)")
        for o, ob in enumerate(s.obstacles):
            if _gap(rb.position_m, ob.center_m) <= rb.radius_m + ob.radius_m:
                raise ScenarioError(f"robots[{i}] overlaps obstacles[{o}]")
        for j in range(i):
            other = s.robots[j]
            if _gap(rb.position_m, other.position_m) <= rb.radius_m + other.radius_m:
                raise ScenarioError(f"robots[{i}] overlaps robots[{j}]")
    for o, ob in enumerate(s.obstacles):
        if math.hypot(*ob.center_m) + ob.radius_m > R:
            raise ScenarioError(f"obstacles[{o}] is not inside the workspace (radius {R} m)")
        for p in range(o):
            if _gap(ob.center_m, s.obstacles[p].center_m) <= ob.radius_m + s.obstacles[p].radius_m:
                raise ScenarioError(f"obstacles[{o}] overlaps obstacles[{p}] (the paper's obstacles are disjoint)")
        if _gap(ob.center_m, s.base.position_m) <= ob.radius_m:
            raise ScenarioError(f"base.position_m lies inside obstacles[{o}]")
    if math.hypot(*s.base.position_m) > R:
        raise ScenarioError(f"base.position_m is outside the workspace (radius {R} m)")
    if math.hypot(*s.target.position_m) >= R:
        raise ScenarioError(f"target.position_m is outside the workspace (radius {R} m)")
    d = s.navigation.collision_range_m
    widest = max(
        (s.robots[i].radius_m + s.robots[j].radius_m for i in range(len(s.robots)) for j in range(i)), default=0.0
    )
    if len(s.robots) > 1 and not widest < d < 2.0 * s.sensing.sweet_spot_radius_m:
        raise ScenarioError(
            f"navigation.collision_range_m must be in ({widest:g}, {2 * s.sensing.sweet_spot_radius_m:g}) m, "
            f"between the widest pair r_i + r_j and 2 r_s (Eq. 15); got {d:g}"
        )
    Q = s.target.Q_m2
    if Q[0][1] != Q[1][0] or Q[0][0] < 0 or Q[1][1] < 0 or Q[0][0] * Q[1][1] < Q[0][1] ** 2:
        raise ScenarioError("target.Q_m2 must be symmetric positive semi-definite")
    tr = s.target.trajectory
    if tr.kind == "circle" and not abs(tr.period_s) >= 2.0 * s.dt_s:
        raise ScenarioError(
            f"target.trajectory.period_s must be non-zero and at least 2 dt_s = {2.0 * s.dt_s:g} s in magnitude for "
            f"a circle (a turn in fewer than two steps is no path to follow), got {tr.period_s:g}"
        )
    if tr.kind == "waypoints" and (not tr.waypoints_m or tr.speed_m_s <= 0.0):
        raise ScenarioError("target.trajectory needs waypoints_m and speed_m_s > 0 for kind 'waypoints'")
    if tr.speed_m_s * s.dt_s > 2.0 * R:
        raise ScenarioError(
            f"target.trajectory.speed_m_s = {tr.speed_m_s:g} m/s crosses the whole workspace ({2 * R:g} m) in one "
            f"step of dt_s = {s.dt_s:g} s"
        )
    res = s.channel.map_resolution_m
    cells = math.ceil(2.0 * R / res)
    if cells > MAX_MAP_CELLS_PER_SIDE:
        raise ScenarioError(
            f"workspace.radius_m = {R:g} m at channel.map_resolution_m = {res:g} m needs SNR maps of {cells} cells a "
            f"side, more than {MAX_MAP_CELLS_PER_SIDE}: use a smaller workspace or a coarser resolution"
        )


def _gap(a: Point, b: Point) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])
