"""Step Jacobians that FMUs declare, and the interface Jacobian the master assembles from them.

Convention (docs/orchestrator.md, "Interface Jacobian"): an FMU that takes end-of-step inputs
may declare, in the same vendor annotation as its input convention, the derivatives of its
outputs at the end of a step with respect to its inputs at the end of that step, with the
state at the start of the step and every other input fixed (the Jacobian of its step map)::

    <VendorAnnotations>
      <Tool name="railcosim">
        <Inputs convention="end-of-step">
          <StepJacobian>
            <Derivative output="y[1]" input="u[2]" variable="jacobian.y_u[1,2]"/>
            <Derivative output="y[2]" input="u[1]" value="0"/>
            <Independent output="x"/>
          </StepJacobian>
        </Inputs>
      </Tool>
    </VendorAnnotations>

- ``Derivative ... variable``: the value of that Real output, read after fmi2DoStep(t, H)
  (and before the next fmi2DoStep or fmi2SetFMUstate), is d output(t + H) / d input(t + H)
  of that step;
- ``Derivative ... value``: a constant derivative;
- ``Independent``: the output does not depend on any input over a step (its row is zero).

Every pair not declared is unknown. (StepJacobian sits inside Inputs because the FMI 2.0
schema allows one element in a Tool, and the derivatives refer to the end-of-step inputs.)
Pure numpy and the standard library: no FMI call here; the master reads the variables
through its slaves.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from xml.etree import ElementTree

import numpy as np

from .slave import VariableInfo

JACOBIAN_ELEMENT = "StepJacobian"
"""Element inside ``<Tool name="railcosim"><Inputs ...>`` that declares the step Jacobian."""


@dataclass(frozen=True)
class Derivative:
    """d output / d input over one step: from a Real output ``variable`` or a constant."""

    output: str
    input: str
    variable: str | None = None
    value: float = 0.0


@dataclass(frozen=True)
class StepJacobian:
    """What an FMU declares about its step Jacobian (see the module docstring)."""

    derivatives: tuple[Derivative, ...] = ()
    independent: tuple[str, ...] = ()
    """Outputs that depend on no input over a step."""

    @property
    def variables(self) -> list[str]:
        """The Real outputs that carry derivative values, in declaration order."""
        return [d.variable for d in self.derivatives if d.variable is not None]


def parse_step_jacobian(tool: ElementTree.Element, variables: Mapping[str, VariableInfo],
                        label: str) -> StepJacobian | None:
    """The step Jacobian declared under a ``<Tool name="railcosim">`` element (its
    ``Inputs/StepJacobian``), or None.

    Every problem (unknown or misdeclared variables, a derivative given twice or both ways,
    a value that is not a finite number) is collected into one ValueError naming the FMU
    (``label``) and the element.
    """
    element = tool.find(f"Inputs/{JACOBIAN_ELEMENT}")
    if element is None:
        return None
    problems: list[str] = []
    derivatives: list[Derivative] = []
    independent: list[str] = []
    seen: set[tuple[str, str]] = set()

    def check(name: str | None, causality: str, what: str) -> bool:
        var = variables.get(name) if name else None
        if var is None:
            problems.append(f"{what} {name!r} is not a variable of the FMU")
            return False
        if var.causality != causality or var.type != "Real":
            problems.append(f"{what} {name!r} must be a Real {causality} (it is a "
                            f"{var.type} {var.causality})")
            return False
        return True

    for child in element:
        where = f"{JACOBIAN_ELEMENT}/{child.tag}"
        if child.tag == "Independent":
            output = child.get("output")
            if check(output, "output", f"{where} output"):
                assert output is not None
                independent.append(output)
            continue
        if child.tag != "Derivative":
            problems.append(f"{where}: unknown element (allowed: Derivative, Independent)")
            continue
        output, input_, variable, value = (child.get(k) for k in
                                           ("output", "input", "variable", "value"))
        ok = check(output, "output", f"{where} output")
        ok = check(input_, "input", f"{where} input") and ok
        if (variable is None) == (value is None):
            problems.append(f"{where} {output} / {input_}: give exactly one of 'variable' "
                            "(a Real output holding the value) and 'value' (a constant)")
            continue
        if variable is not None:
            ok = check(variable, "output", f"{where} variable") and ok
            number = 0.0
        else:
            assert value is not None  # exactly one of the two is given
            try:
                number = float(value)
            except ValueError:
                number = math.nan
            if not math.isfinite(number):
                problems.append(f"{where} {output} / {input_}: value = {value!r}: must be a "
                                "finite number")
                ok = False
        if ok:
            assert output is not None and input_ is not None
            if (output, input_) in seen:
                problems.append(f"{where}: d {output} / d {input_} is declared twice")
                continue
            seen.add((output, input_))
            derivatives.append(Derivative(output, input_, variable, number))
    both = sorted({d.output for d in derivatives} & set(independent))
    if both:
        problems.append(f"{JACOBIAN_ELEMENT}: output(s) {both} declared Independent and with "
                        "derivatives")
    if problems:
        raise ValueError(f"{label}: vendor annotation railcosim {JACOBIAN_ELEMENT}: "
                         + "; ".join(problems))
    return StepJacobian(tuple(derivatives), tuple(independent))


def _rows_index(indices: np.ndarray) -> np.ndarray | slice:
    """Row indices as the slice of the same rows if they are consecutive and ascending: a[k0:k1]
    reads and assigns the rows a[ks] does, several times faster on a 2-d array (a slice read is
    a view: the callers copy it where it must be one)."""
    indices = np.asarray(indices, dtype=int)
    if len(indices) and np.array_equal(indices, np.arange(indices[0], indices[0] + len(indices))):
        return slice(int(indices[0]), int(indices[0]) + len(indices))
    return indices


class _SlaveBlock:
    """One slave's part: its connected outputs x connected inputs, and where values come from."""

    def __init__(self, declared: StepJacobian | None, variables: Mapping[str, VariableInfo],
                 output_names: Sequence[str], input_names: Sequence[str]) -> None:
        rows = {name: a for a, name in enumerate(output_names)}
        cols: dict[str, list[int]] = {}
        for b, name in enumerate(input_names):
            cols.setdefault(name, []).append(b)
        shape = (len(output_names), len(input_names))
        self.known = np.zeros(shape, dtype=bool)
        self.constant = np.zeros(shape)
        self.value_refs: list[int] = []
        self._targets: list[tuple[int, int]] = []  # (row, col) of each value read
        self._rows = self._cols = np.zeros(0, dtype=int)
        if declared is None:
            return
        for name in declared.independent:
            if name in rows:
                self.known[rows[name], :] = True
        for d in declared.derivatives:
            if d.output not in rows or d.input not in cols:
                continue  # not part of the coupling
            a = rows[d.output]
            for b in cols[d.input]:
                self.known[a, b] = True
                if d.variable is None:
                    self.constant[a, b] = d.value
                else:
                    self.value_refs.append(variables[d.variable].value_reference)
                    self._targets.append((a, b))
        self._rows = np.array([a for a, _ in self._targets], dtype=int)
        self._cols = np.array([b for _, b in self._targets], dtype=int)
        self._all_finite = np.ones(len(self._targets), dtype=bool).tobytes()
        # flat positions in the (C-ordered) block: put() sets what block[rows, cols] = sets
        self._flat = self._rows * shape[1] + self._cols
        nonzero = self.constant != 0
        nonzero[self._rows, self._cols] = True
        self._nonzero = nonzero.tobytes()
        """(block != 0).tobytes() of a block whose values read are all finite and non-zero."""

    @property
    def declares(self) -> bool:
        return bool(self.known.any())

    def matrix(self, values: Sequence[float] | None) -> np.ndarray:
        """The block with the values read (non-finite values count as unknown: zero)."""
        return self.matrix_and_finite(values)[0]

    def matrix_and_finite(self, values: Sequence[float] | None
                          ) -> tuple[np.ndarray, bytes | None]:
        """`matrix`, and which values were finite (None without values)."""
        block = self.constant.copy()
        if values is None:
            return block, None
        if len(values) != len(self._targets):
            raise ValueError(f"{len(values)} values for {len(self._targets)} derivatives")
        read = np.array(values, dtype=float)
        if read.ndim != 1:
            read = read.reshape(len(self._targets))
        if math.isfinite(read.sum()):  # a finite sum: every value is finite (no where needed)
            if self._targets:
                block[self._rows, self._cols] = read
            return block, self._all_finite
        finite = np.isfinite(read)
        if self._targets:
            block[self._rows, self._cols] = np.where(finite, read, 0.0)
        return block, finite.tobytes()

    def read(self, values: Sequence[float] | None) -> tuple[np.ndarray, bytes | None, bytes]:
        """`matrix_and_finite`, and the block's pattern of non-zero entries as bytes
        ((block != 0).tobytes()). A list of finite, non-zero floats (what the master reads)
        takes a shorter way to the same block: it is assigned as it is (the same float64
        values np.array gives), a finite Python sum tells that every value is finite, and
        the pattern is then the one worked out at construction."""
        if type(values) is list and self._targets and \
                len(values) == len(self._targets) <= _QUICK_READ and \
                all(type(v) is float for v in values):
            if math.isfinite(sum(values)) and 0.0 not in values:
                block = self.constant.copy()
                block.put(self._flat, values)
                return block, self._all_finite, self._nonzero
        block, finite = self.matrix_and_finite(values)
        return block, finite, (block != 0).tobytes()

    def unknown(self, values: Sequence[float] | None) -> np.ndarray:
        mask = ~self.known
        if values is not None:
            for (a, b), value in zip(self._targets, values, strict=True):
                if not math.isfinite(value):
                    mask[a, b] = True
        return mask


_QUICK_READ = 32
"""Most values of a block for `_SlaveBlock.read`'s shorter way (its per-value checks in Python
cost more than numpy's array path for the larger blocks of trains)."""


class InterfaceJacobian:
    """Assembles d G / d x, G the map of one pass over the slaves from the tear variables x.

    ``inputs[j]`` = (source index of each connected input of slave j, whether it reads the
    iterate); ``outputs[j]`` = the source indices of slave j's connected outputs; ``tear`` the
    tear variables' source indices. A slave contributes only if it is fed its end-of-step
    values (``use[j]``): the declared derivatives refer to those.

    Pairs not declared are taken as zero in the assembled matrix and reported by
    `complete`; columns of tear variables whose image depends on no tear variable (their
    rows are known zero: exact after the first pass, e.g. prescribed positions) do not count
    as missing, since those variables do not change after the first pass.
    """

    def __init__(self, blocks: Sequence[_SlaveBlock], inputs: Sequence[tuple[np.ndarray,
                 np.ndarray]], outputs: Sequence[np.ndarray], tear: np.ndarray,
                 n_sources: int, use: Sequence[bool]) -> None:
        self.blocks = [block if ok else None for block, ok in zip(blocks, use, strict=True)]
        self.inputs = list(inputs)
        self.outputs = list(outputs)
        self.tear = np.asarray(tear, dtype=int)
        self.n_sources = n_sources
        # per slave with connected outputs: (j, its block, output indices, the input
        # sensitivities' part known from the structure (rows of the iterate's inputs), the
        # (row, source) of the inputs fed fresh outputs); `complete` per pattern of zeros
        position = {int(k): p for p, k in enumerate(self.tear)}
        self._plans = []
        self._template_patterns: dict[int, bytes] = {}
        for j, block in enumerate(self.blocks):
            idx, reads_guess = self.inputs[j]
            ks = self.outputs[j]
            if not len(ks):
                continue
            template = np.zeros((len(idx), len(self.tear)))
            fresh_rows, fresh_sources = [], []
            for b, (k, guess) in enumerate(zip(idx, reads_guess, strict=True)):
                if guess:
                    template[b, position[int(k)]] = 1.0
                else:
                    fresh_rows.append(b)
                    fresh_sources.append(int(k))
            fresh = (_rows_index(np.array(fresh_rows, dtype=int)),
                     _rows_index(np.array(fresh_sources, dtype=int)), len(fresh_rows))
            template.flags.writeable = False  # `assemble` uses it as it is where it can
            self._template_patterns[j] = (template != 0).tobytes()
            self._plans.append((j, block, _rows_index(ks), len(ks), template, fresh))
        self._tear_rows = _rows_index(self.tear)
        self._complete: dict[tuple, bool] = {}

    @classmethod
    def build(cls, slaves: Sequence, input_names: Sequence[Sequence[str]],
              inputs: Sequence[tuple[np.ndarray, np.ndarray]],
              sources: Sequence[tuple[str, str]], outputs: Sequence[np.ndarray],
              tear: np.ndarray, modes: Sequence[str]) -> InterfaceJacobian:
        blocks = []
        for j, slave in enumerate(slaves):
            declared = getattr(slave, "step_jacobian", None)
            out_names = [sources[k][1] for k in outputs[j]]
            blocks.append(_SlaveBlock(declared, slave.variables, out_names, input_names[j]))
        use = [mode == "end-of-step" for mode in modes]
        return cls(blocks, inputs, outputs, tear, len(sources), use)

    @property
    def available(self) -> bool:
        """True if any slave fed end-of-step values declares a part of its Jacobian."""
        return any(block is not None and block.declares for block in self.blocks)

    def value_refs(self, j: int) -> list[int]:
        """Value references to read from slave j after its doStep (may be empty)."""
        block = self.blocks[j]
        return [] if block is None else block.value_refs

    def assemble(self, values: Sequence[Sequence[float] | None]) -> tuple[np.ndarray, bool]:
        """(d G / d x over the tear variables, complete) from the values read per slave.

        The numbers as `assemble_full` computes them (the same products in the same order);
        `complete` from it once per pattern of zero and non-finite entries (all it depends on).
        """
        total = np.zeros((self.n_sources, len(self.tear)))
        pattern = []
        for j, block, ks, outputs, template, fresh in self._plans:
            rows, sources, count = fresh
            if count:
                d_in = template.copy()
                d_in[rows] = total[sources]  # copies: the rows as assemble_full sets them
                d_in_pattern = (d_in != 0).tobytes()
            else:
                d_in = template  # read only below
                d_in_pattern = self._template_patterns[j]
            if block is None:
                block_values = np.zeros((outputs, len(d_in)))
                finite: bytes | None = None
                nonzero = (block_values != 0).tobytes()
            else:
                block_values, finite, nonzero = block.read(values[j])
            total[ks] = block_values @ d_in
            pattern.append((d_in_pattern, nonzero, finite))
        key = tuple(pattern)
        complete = self._complete.get(key)
        if complete is None:
            complete = self.assemble_full(values)[1]
            if len(self._complete) < 64:
                self._complete[key] = complete
        tear = self._tear_rows
        return (total[tear].copy() if type(tear) is slice else total[tear]), complete

    def assemble_full(self, values: Sequence[Sequence[float] | None]
                      ) -> tuple[np.ndarray, bool]:
        """`assemble` worked out from scratch, the unknown entries propagated with the
        numbers."""
        n_tear = len(self.tear)
        position = {int(k): p for p, k in enumerate(self.tear)}
        total = np.zeros((self.n_sources, n_tear))
        unknown = np.zeros((self.n_sources, n_tear), dtype=bool)
        zero_rows = np.ones(self.n_sources, dtype=bool)  # structurally zero so far
        for j, block in enumerate(self.blocks):
            idx, reads_guess = self.inputs[j]
            ks = self.outputs[j]
            if not len(ks):
                continue
            d_in = np.zeros((len(idx), n_tear))
            u_in = np.zeros((len(idx), n_tear), dtype=bool)
            for b, (k, guess) in enumerate(zip(idx, reads_guess, strict=True)):
                if guess:
                    d_in[b, position[int(k)]] = 1.0
                else:
                    d_in[b] = total[k]
                    u_in[b] = unknown[k]
            if block is None:
                block_values = np.zeros((len(ks), len(idx)))
                block_unknown = np.ones((len(ks), len(idx)), dtype=bool)
            else:
                block_values = block.matrix(values[j])
                block_unknown = block.unknown(values[j])
            total[ks] = block_values @ d_in
            # an entry is unknown if an unknown derivative meets a non-zero (or unknown)
            # sensitivity of its input, or a known one meets an unknown sensitivity
            reach = (d_in != 0) | u_in
            unknown[ks] = ((block_unknown.astype(int) @ reach.astype(int)) > 0) | (
                ((~block_unknown).astype(int) @ u_in.astype(int)) > 0)
            zero_rows[ks] = ~block_unknown.any(axis=1) & ~np.any(block_values != 0, axis=1) \
                if len(idx) else True
        jacobian = total[self.tear]
        missing = unknown[self.tear]
        fixed = zero_rows[self.tear]  # tear variables whose image is known not to vary
        complete = not bool(missing[:, ~fixed].any())
        return jacobian, complete
