"""``EvalConfig``: the settings of ``toolsynth eval`` (``learning.experiments``), without torch,
so the command line builds its flags from them quickly."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from learning.config import as_flags
from learning.errors import LearningError
from learning.imagine_config import METHODS, ImagineConfig, check_region, check_verify_margin
from learning.train_config import check_device


@dataclass(frozen=True)
class ImaginationMethod:
    """One imagination method of ``toolsynth eval``: everything the experiment, Table 1 and its
    figure need to know of it.

    Attributes:
      name: its ``--methods`` name, the key of its results and its ``meshes/<name>/`` folder.
      label: its column head in Table 1.
      column: its place among Table 1's imagination columns (the paper's order).
      colour: its bars in ``table1.png`` (a matplotlib colour).
      variant: the checkpoint whose ψ, ψ' and σ it uses; None only for the oracle, which searches
        the tool family with the 2D check (``learning.oracle``), the one method without a model.
      step: how it moves z_T (``ImagineConfig.method``: gradient or random-walk); None: the oracle.
      steered_by_sigmas: whether a ``--sigmas`` ensemble of its variant steers it in place of the
        checkpoint's own σ.
    """

    name: str
    label: str
    column: int
    colour: str
    variant: str | None
    step: str | None
    steered_by_sigmas: bool

    def __post_init__(self) -> None:
        if ((self.step is None) != (self.variant is None) or self.step not in (None, *METHODS)
                or (self.step is None and self.name != "oracle")):
            raise LearningError(f"imagination method {self.name!r}: step must be one of {list(METHODS)} with a "
                                f"variant, or None for both for the oracle's search; got {self.step!r}, "
                                f"{self.variant!r}")


#: In the order ``toolsynth eval`` runs them.
IMAGINATION_METHOD_TABLE = (
    ImaginationMethod("task-driven", "Img. task-driven", 2, "tab:blue", "task-driven", "gradient", True),
    ImaginationMethod("task-unaware", "Img. task-unaware", 1, "tab:orange", "task-unaware", "gradient", True),
    # the paper's baseline walks the task-driven latent space, by the checkpoint's own σ
    ImaginationMethod("random-walk", "Img. random walk", 0, "tab:grey", "task-driven", "random-walk", False),
    ImaginationMethod("oracle", "Img. oracle", 3, "tab:green", None, None, False),
)
IMAGINATION_METHODS = tuple(m.name for m in IMAGINATION_METHOD_TABLE)
IMAGINATION_SPLITS = ("test-imagination", "val")
#: Where and how fast the paper's imagination steps (§4): on z_T itself, lr 0.01, unbounded.
PAPER_SETTINGS = {"lr": ImagineConfig.lr, "latent_region": 0.0, "latent_space": "z"}


def checkpoint_settings(config: dict) -> dict:
    """The imagination settings (``lr``, ``latent_region``, ``latent_space``) a checkpoint's σ was
    hardened for (its config's ``hardening``, ``learning.hardening``); the paper's for any other."""
    hardening = config.get("hardening") or {}
    return {"lr": float(hardening.get("imagine_lr", PAPER_SETTINGS["lr"])),
            "latent_region": float(hardening.get("latent_region", PAPER_SETTINGS["latent_region"])),
            "latent_space": str(hardening.get("latent_space", PAPER_SETTINGS["latent_space"]))}


@dataclass(frozen=True)
class EvalConfig:
    """``toolsynth eval`` options.

    Attributes:
      checkpoints: the task-driven and the task-unaware checkpoint (each file names its variant);
        one is enough when the methods run need only its variant (selection then scores with it alone).
      data: dataset root holding ``test-selection`` and ``test-imagination`` (and ``train``, whose
        latents a latent region is fitted to).
      out: directory for table1.md, table1.json, table1.png, figures and the imagined meshes.
      n: instances per experiment, the same number of each type (0 = the whole split).
      max_steps: imagination step budget S (paper §4: 10,000).
      lr: imagination step size η (paper §4: 0.01). Not given: the one the checkpoints' σ was
        hardened with (``toolsynth harden``; 0.1 for the shipped hardened files), else 0.01.
      threshold: success threshold γ (paper §4: 0.997).
      device: auto (CUDA when present), cpu, cuda or cuda:N.
      strips: tool-evolution strips drawn per method.
      seed: seed of the input views and the random walk.
      optimizer: ``adam`` (appendix B: all experiments use Adam) or ``sgd`` for the gradient methods.
      random_walk_scale: the random walk's per-dimension step scale: ``gradient`` (η |∂L/∂z_T|, the
        paper's words) or ``matched`` (an extension: the magnitude of the step the optimizer takes
        from the same gradients; ``learning.imagination``).
      imagination_split: split whose infeasible (task, tool) items are the imagination instances:
        ``test-imagination`` for Table 1, ``val`` to study settings without touching the test set.
      methods: imagination methods to run (``IMAGINATION_METHOD_TABLE``).
      selection: run the tool-selection experiment (on test-selection).
      selection_mirror: an extension: score every tool on the pair as given and on its mirror image
        (``learning.selection.select_tools``).
      imagination: run the tool-imagination experiment (``methods``).
      latent_region: an extension, 0 = off (the paper). v in (0, 1]: after every step, project
        z_T onto the principal axes holding a share v of the variance of 2,000 training tools'
        latents and clip it to their range there (1 = the plain per-dimension box;
        ``learning.imagination.LatentRegion``). Not given: the hardened checkpoints' own, else 0.
      latent_space: an extension: ``z`` steps z_T itself (the paper); ``principal`` steps the
        whitened principal coordinates of the training latents on the axes that ``latent_region``
        selects, clipped to their range (``learning.imagination.PrincipalCoordinates``). Not
        given: the hardened checkpoints' own, else ``z``.
      workers: processes that judge the imagined meshes and run the oracle (1 = this one); the
        results are the same for any number.
      sigmas: an extension: σ ensemble files (``toolsynth ensemble``), each matched to the
        checkpoint it was built for; that variant's imagination then follows the least convinced
        of its σ (``learning.ensemble``). Selection and the random walk keep the checkpoint's σ.
      verify_every: an extension, 0 = off (the paper): every this many steps, every method but the
        oracle judges the tool each instance has reached with the 2D check and stops the instance
        once it passes (``learning.imagination.ImagineConfig.verify_every``).
      verify_margin: with ``verify_every``: grow every obstacle by this much [m] for the check on
        the way, so a tool it stops has some pose that clears the obstacles by that much. The final
        verdict, and the proving pose it gives the robot, are chosen on the task as it is. 0.005 is
        the robot's IK position tolerance (``validate.ik.IKConfig``).
    """

    checkpoints: tuple[Path, ...]
    data: Path
    out: Path
    n: int = 0
    max_steps: int = 10_000
    lr: float | None = None
    threshold: float = 0.997
    device: str = "auto"
    strips: int = 10
    seed: int = 0
    optimizer: str = "adam"
    random_walk_scale: str = "gradient"
    imagination_split: str = "test-imagination"
    methods: tuple[str, ...] = field(default=IMAGINATION_METHODS, metadata={
        "help": f"imagination methods to run, some of {', '.join(IMAGINATION_METHODS)}"})
    selection: bool = True
    selection_mirror: bool = False
    imagination: bool = True
    latent_region: float | None = None
    latent_space: str | None = None
    workers: int = 1
    sigmas: tuple[Path, ...] = ()
    verify_every: int = 0
    verify_margin: float = 0.0

    def __post_init__(self) -> None:
        check_verify_margin(self.verify_margin, self.verify_every)
        if self.workers < 1:
            raise LearningError(f"--workers must be >= 1, got {self.workers}")
        check_device(self.device)
        if len(self.checkpoints) not in (1, 2):
            raise LearningError(f"--checkpoints takes one or two files (a task-driven and a task-unaware "
                                f"checkpoint), got {len(self.checkpoints)}")
        if self.n < 0 or self.strips < 0:
            raise LearningError(f"--n and --strips must be >= 0, got {self.n}, {self.strips}")
        check_region(self.latent_region, self.latent_space)  # what is given; the rest once the checkpoints say
        try:  # checked here, before any work, and said with the flags' names
            self.imagine_config("gradient")
        except LearningError as exc:
            raise as_flags(exc) from None
        if self.imagination_split not in IMAGINATION_SPLITS:
            raise LearningError(f"--imagination-split must be one of {list(IMAGINATION_SPLITS)}, "
                                f"got {self.imagination_split!r}")
        if not (self.selection or self.imagination):
            raise LearningError("--no-selection and --no-imagination leave nothing to run; keep at least one")
        if not self.imagination:
            object.__setattr__(self, "methods", ())
        bad = [m for m in self.methods if m not in IMAGINATION_METHODS]
        if bad or (self.imagination and not self.methods):
            raise LearningError(f"--methods must be some of {list(IMAGINATION_METHODS)}, got {list(self.methods)}")
        object.__setattr__(self, "methods", tuple(self.methods))

    def with_checkpoint_settings(self, configs: dict[str, dict]) -> EvalConfig:
        """This config with ``lr``, ``latent_region`` and ``latent_space`` that were not given taken
        from the checkpoints (``configs``: their config by variant) whose variant an imagination
        method of the run uses (``checkpoint_settings``). Raises when those checkpoints differ in a
        setting not given."""
        used = {m.variant for m in IMAGINATION_METHOD_TABLE if m.name in self.methods and m.variant}
        stored = {v: checkpoint_settings(c) for v, c in configs.items() if v in used}
        chosen = {"latent_space": "z"} if self.latent_region == 0 and self.latent_space is None else {}  # no region
        for name, value in (("lr", self.lr), ("latent_region", self.latent_region), ("latent_space", self.latent_space)):
            found = {s[name] for s in stored.values()} or {PAPER_SETTINGS[name]}
            if value is None and len(found) > 1:
                raise LearningError(f"the checkpoints were hardened with different imagination settings "
                                    f"({'; '.join(f'{v}: {s}' for v, s in stored.items())}); choose with --lr, "
                                    f"--latent-region and --latent-space")
            chosen.setdefault(name, next(iter(found)) if value is None else value)
        return replace(self, **chosen)

    def imagine_config(self, method: str) -> ImagineConfig:
        """The imagination settings of a method's run (``gradient`` or ``random-walk``); an ``lr`` not
        given stands for the paper's until ``with_checkpoint_settings``."""
        lr = PAPER_SETTINGS["lr"] if self.lr is None else self.lr
        return ImagineConfig(method, lr, self.max_steps, self.threshold, seed=self.seed,
                             optimizer=self.optimizer, random_walk_scale=self.random_walk_scale,
                             verify_every=self.verify_every)
