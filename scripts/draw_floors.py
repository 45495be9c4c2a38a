"""Draw the package's floors and the imports between them: docs/design/floors.png.

The floors are the layers of the import-linter contract in pyproject.toml (the same list
``make lint`` checks); the imports are read by grimp (import-linter's graph: module level,
in functions and under TYPE_CHECKING). Each floor is a band, top to bottom; each box a
package or module of it, with its lines of code; on the right, a matrix of the module-to-module
imports from floor to floor (row imports column). An import that runs up, or within a floor
between independent siblings, would be listed in red (there are none while the contract
holds).

    python scripts/draw_floors.py [--out docs/design/floors.png]

Needs the ``test`` and ``analysis`` extras (grimp comes with import-linter, matplotlib with
analysis).
"""

from __future__ import annotations

import argparse
import tomllib
from collections import Counter
from pathlib import Path

import grimp
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.patches import FancyBboxPatch

ROOT = Path(__file__).resolve().parents[1]


def floors_from_pyproject() -> tuple[list[list[str]], list[bool]]:
    """The layers of the first import-linter ``layers`` contract, top first; each a list of
    module names (a ``:`` or ``|`` separated layer gives several), and whether its members
    are independent (``|``: they may not import each other)."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["importlinter"]
    for contract in cfg["contracts"]:
        if contract["type"] == "layers":
            layers = contract["layers"]
            return (
                [[m.strip() for m in layer.replace("|", ":").split(":")] for layer in layers],
                ["|" in layer for layer in layers],
            )
    raise SystemExit("pyproject.toml has no import-linter layers contract")


def lines_of(module: str) -> int:
    rel = Path(*module.split("."))
    path = ROOT / rel
    files = list(path.rglob("*.py")) if path.is_dir() else [path.with_suffix(".py")]
    return sum(len(f.read_text().splitlines()) for f in files if f.exists())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(ROOT / "docs/design/floors.png"))
    args = ap.parse_args()

    floors, independent = floors_from_pyproject()
    floor_of = {m: k for k, layer in enumerate(floors) for m in layer}
    graph = grimp.build_graph("gyroservice")

    def owner(module: str) -> str | None:
        parts = module.split(".")
        for n in range(len(parts), 0, -1):
            name = ".".join(parts[:n])
            if name in floor_of:
                return name
        return None

    between: Counter[tuple[int, int]] = Counter()
    bad: list[tuple[str, str]] = []
    for m in graph.modules:
        a = owner(m)
        if a is None:
            continue
        for imported in graph.find_modules_directly_imported_by(m):
            b = owner(imported)
            if b is None or a == b:
                continue
            fa, fb = floor_of[a], floor_of[b]
            if fa < fb or (fa == fb and not independent[fa]):
                between[(fa, fb)] += 1
            else:
                bad.append((m, imported))

    n = len(floors)
    fig, ax = plt.subplots(figsize=(13, 0.62 * n + 1.2))
    ax.set_xlim(0, 13)
    ax.set_ylim(-0.6, n)
    ax.axis("off")
    y_of = {k: n - 1 - k for k in range(n)}
    for k, layer in enumerate(floors):
        y = y_of[k]
        ax.add_patch(
            FancyBboxPatch(
                (0.05, y - 0.38),
                9.3,
                0.76,
                boxstyle="round,pad=0.01",
                fc="#f3f1ea" if k % 2 else "#e9eef3",
                ec="none",
            )
        )
        width = 9.0 / len(layer)
        for j, m in enumerate(layer):
            x = 0.2 + j * width
            ax.add_patch(
                FancyBboxPatch(
                    (x, y - 0.28), width - 0.15, 0.56, boxstyle="round,pad=0.02", fc="white", ec="#456"
                )
            )
            label = m.removeprefix("gyroservice.")
            ax.text(
                x + (width - 0.15) / 2,
                y + 0.06,
                label,
                ha="center",
                va="center",
                fontsize=9 if len(layer) < 6 else 7,
                family="monospace",
            )
            ax.text(
                x + (width - 0.15) / 2,
                y - 0.17,
                f"{lines_of(m)} lines",
                ha="center",
                va="center",
                fontsize=6,
                color="#667",
            )
    # on the right, the imports as a matrix: row = the importing floor, column = the imported
    # one; everything sits on or below the diagonal when no import runs up
    x0, cell = 9.6, 3.2 / n
    for k in range(n):
        ax.text(x0 + (k + 0.5) * cell, n - 0.55, str(k + 1), ha="center", fontsize=5, color="#667")
        ax.text(x0 - 0.08, y_of[k], str(k + 1), ha="right", va="center", fontsize=5, color="#667")
    biggest = max(between.values(), default=1)
    for (fa, fb), count in between.items():
        ax.add_patch(
            plt.Rectangle(
                (x0 + fb * cell, y_of[fa] - 0.5 * cell),
                cell * 0.92,
                cell * 0.92,
                fc=plt.cm.Blues(0.25 + 0.75 * count / biggest),
                ec="none",
            )
        )
        ax.text(
            x0 + (fb + 0.46) * cell,
            y_of[fa] - 0.04 * cell,
            str(count),
            ha="center",
            va="center",
            fontsize=4.5,
            color="black" if count < biggest / 2 else "white",
        )
    for fa in range(n):  # the diagonal
        ax.add_patch(
            plt.Rectangle(
                (x0 + fa * cell, y_of[fa] - 0.5 * cell),
                cell * 0.92,
                cell * 0.92,
                fill=False,
                ec="#bbb",
                lw=0.4,
            )
        )
    ax.text(x0, -0.45, "imports: row imports column", fontsize=6, color="#456")
    ax.text(
        0.05,
        n - 0.45,
        f"{n} floors, top to bottom; {sum(between.values())} module imports between "
        f"them, {len(bad)} against the floors",
        fontsize=9,
        va="bottom",
        color="#a22" if bad else "#333",
    )
    for i, (m, imported) in enumerate(bad[:8]):
        ax.text(9.5, -0.4 + 0.3 * i, f"{m} -> {imported}", fontsize=6, color="#a22")
    fig.tight_layout()
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"{args.out}: {n} floors, {sum(between.values())} downward imports, {len(bad)} against the floors")


if __name__ == "__main__":
    main()
