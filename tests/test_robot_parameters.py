"""Each shipped robot's description carries its source's numbers to every printed digit.

``robots/<name>/README.md`` transcribes the source's parameter table under its full citation; this test
parses the Markdown tables there (header row, separator row, rows) and checks the description that
``nasrem.load_robot(name)`` loads from ``robots/<name>/<name>.yaml`` against them.

Tolerance: none. A printed value is the float of its decimal text, the description's is the float of
its YAML decimal text, and the two must be equal (``==``): a value that drops or changes a printed
digit fails. The only departures are the ones each README documents, applied here as written there:

- α printed ±1.5708 is ±π/2 to the printed digits; the descriptions carry ±π/2 exactly;
- Panda, row 7: Gaz et al. give the centre of mass in the FCI frame 7, d_7 = 0.107 m before the flange
  frame that is the description's frame 7 (same axes): z - d_7, in decimal arithmetic, so the result is
  again the decimal the README prints;
- PUMA 560, link 1: the published m = 0 and Ixx = Izz = 0 are made physical (1e-3 kg, 0.175 kg m²),
  unobservable in the dynamics (its README says why);
- Stanford arm: kinematics only; the description carries none of the inertial and actuator columns.
"""

from __future__ import annotations

import copy
import math
import re
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

import nasrem
from nasrem.description.robot_description import Motor, RobotDescription, available_robots, pose_from_xyz_rpy

ROBOTS_DIR = Path(__file__).resolve().parents[1] / "robots"
#: Robots made from another shipped one rather than from publications, and the test that checks them.
DERIVED = {"puma560_wl": "tests/test_whitney_lozinski.py"}
SHIPPED = [name for name in available_robots() if name not in DERIVED]
KINEMATICS_ONLY = {"stanford"}  # its README: masses and centres of mass not physically consistent

# ---- a small Markdown table parser ----------------------------------------------------------------
_SEPARATOR_CELL = re.compile(r"^:?-{3,}:?$")
_UNESCAPED_PIPE = re.compile(r"(?<!\\)\|")


@dataclass(frozen=True)
class Table:
    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]

    def records(self) -> list[dict[str, str]]:
        """Rows keyed by the first word of each header cell (``a [m]`` -> ``a``, ``Tc+ / Tc- [...]`` -> ``Tc+``)."""
        keys = [cell.split()[0] for cell in self.header]
        assert len(set(keys)) == len(keys), f"ambiguous header {self.header}"
        return [dict(zip(keys, row, strict=True)) for row in self.rows]


def _cells(line: str) -> tuple[str, ...]:
    s = line.strip()
    if not (s.startswith("|") and s.endswith("|")):
        raise ValueError(f"not a table row: {line!r}")
    return tuple(c.strip() for c in _UNESCAPED_PIPE.split(s[1:-1]))


def _is_separator(line: str) -> bool:
    s = line.strip()
    return s.startswith("|") and all(_SEPARATOR_CELL.match(c) for c in _cells(s))


def parse_tables(text: str) -> list[Table]:
    """Every Markdown table in ``text``: a header row, a separator row, then the rows up to the first
    line that does not start with ``|``. A row with another number of cells than the header is an error."""
    lines = text.splitlines()
    tables: list[Table] = []
    i = 0
    while i + 1 < len(lines):
        if not (lines[i].lstrip().startswith("|") and _is_separator(lines[i + 1])):
            i += 1
            continue
        header = _cells(lines[i])
        if len(_cells(lines[i + 1])) != len(header):
            raise ValueError(f"line {i + 2}: the separator does not match the header's {len(header)} columns")
        rows = []
        j = i + 2
        while j < len(lines) and lines[j].lstrip().startswith("|"):
            row = _cells(lines[j])
            if len(row) != len(header):
                raise ValueError(f"line {j + 1}: {len(row)} cells, the header has {len(header)}")
            rows.append(row)
            j += 1
        tables.append(Table(header, tuple(rows)))
        i = j
    return tables


# ---- printed values ---------------------------------------------------------------------------------
_PI_MULTIPLE = re.compile(r"^(-?)(\d*)π(?:/(\d+))?$")


def number(text: str) -> float:
    """The float of a printed decimal (``4.970684``, ``3.3e-05``) or of a multiple of π (``-π/4``)."""
    m = _PI_MULTIPLE.match(text)
    if m:
        sign = -1 if m.group(1) else 1
        return sign * int(m.group(2) or 1) * math.pi / int(m.group(3) or 1)
    return float(Decimal(text))  # Decimal refuses anything that is not a decimal number


def texts(cell: str, sep: str = ",") -> list[str]:
    """The items of ``[x, y, z]`` (or of ``a / b`` with ``sep="/"``) as printed."""
    inner = cell[1:-1] if cell.startswith("[") and cell.endswith("]") else cell
    return [t.strip() for t in inner.split(sep)]


def numbers(cell: str, sep: str = ",") -> tuple[float, ...]:
    return tuple(number(t) for t in texts(cell, sep))


def alpha_value(text: str) -> float:
    """A twist angle printed to a few decimals that is a multiple of π/2 to those digits (±1.5708) is
    that multiple exactly, which the descriptions carry; any other printed value is itself."""
    printed = Decimal(text)
    k = round(float(printed) / (math.pi / 2))
    exponent = printed.as_tuple().exponent
    assert isinstance(exponent, int)
    half_unit = Decimal(5) * Decimal(10) ** (exponent - 1)  # half a unit in the last printed digit
    if k != 0 and abs(Decimal(k * (math.pi / 2)) - printed) <= half_unit:
        return k * (math.pi / 2)
    return float(printed)


# ---- what each README says the description must carry -----------------------------------------------
def readme(name: str) -> str:
    return (ROBOTS_DIR / name / "README.md").read_text()


def parameter_table(name: str) -> list[dict[str, str]]:
    """The README's table with one row per link (its first column is ``i``)."""
    found = [t for t in parse_tables(readme(name)) if t.header[0] == "i"]
    assert len(found) == 1, f"robots/{name}/README.md: expected one parameter table, found {len(found)}"
    return found[0].records()


def quantities(name: str) -> dict[str, str]:
    """The README's ``| quantity | value |`` table (base, tool, gravity), keyed by the quantity's text."""
    found = [t for t in parse_tables(readme(name)) if t.header == ("quantity", "value")]
    assert len(found) == 1, f"robots/{name}/README.md: expected one quantity table, found {len(found)}"
    return {row[0]: row[1] for row in found[0].rows}


NO_MOTOR = Motor()


def expected_links(name: str) -> list[dict[str, Any]]:
    """Per link, each field of the description and the value the README's table gives it."""
    rows = parameter_table(name)
    links: list[dict[str, Any]] = []
    for k, row in enumerate(rows):
        assert int(row["i"]) == k + 1, f"{name}: row {k + 1} is numbered {row['i']}"
        link: dict[str, Any] = {
            "joint": row["joint"],
            "a": number(row["a"]),
            "alpha": alpha_value(row["alpha"]),
            "d": number(row["d"]),
            "theta": number(row["theta"]),
            "limits": numbers(row["limits"]),
        }
        if name in KINEMATICS_ONLY:
            link.update(mass=0.0, com=(0.0, 0.0, 0.0), inertia=(0.0,) * 6)
            link.update(motor_inertia=0.0, gear_ratio=1.0, viscous=0.0, coulomb=(0.0, 0.0))
        else:
            link.update(mass=number(row["m"]), com=numbers(row["com"]), inertia=numbers(row["I"]))
            if "Jm" in row:
                link.update(
                    motor_inertia=number(row["Jm"]),
                    gear_ratio=number(row["G"]),
                    viscous=number(row["B"]),
                    coulomb=numbers(row["Tc+"], "/"),
                )
            else:  # no actuator data in the source: none in the description either
                link.update(
                    motor_inertia=NO_MOTOR.inertia,
                    gear_ratio=NO_MOTOR.gear_ratio,
                    viscous=NO_MOTOR.viscous,
                    coulomb=NO_MOTOR.coulomb,
                )
        links.append(link)
    DEPARTURES.get(name, lambda rows, links: None)(rows, links)
    return links


def _panda_com_in_flange_frame(rows: list[dict[str, str]], links: list[dict[str, Any]]) -> None:
    """README, 'Row 7, centre of mass': the source's frame 7 is d_7 before the flange, the description's frame 7."""
    x, y, z = texts(rows[-1]["com"])
    links[-1]["com"] = (number(x), number(y), float(Decimal(z) - Decimal(rows[-1]["d"])))


# README "Deviations", link 1: the phrase that documents each replaced value, and the value.
PUMA_LINK1_AS_SHIPPED = {"m = 1e-3 kg": ("mass", None, 1.0e-3), "Ixx = Izz = 0.175": ("inertia", (0, 2), 0.175)}


def _puma_link1_made_physical(rows: list[dict[str, str]], links: list[dict[str, Any]]) -> None:
    text = readme("puma560")
    for phrase, (field, indices, value) in PUMA_LINK1_AS_SHIPPED.items():
        assert phrase in text, f"robots/puma560/README.md no longer documents {phrase!r}"
        if indices is None:
            links[0][field] = value
        else:
            v = list(links[0][field])
            for j in indices:
                v[j] = value
            links[0][field] = tuple(v)


DEPARTURES = {"panda": _panda_com_in_flange_frame, "puma560": _puma_link1_made_physical}


def actual_links(desc: RobotDescription) -> list[dict[str, Any]]:
    return [
        {
            "joint": lk.joint,
            "a": lk.a,
            "alpha": lk.alpha,
            "d": lk.d,
            "theta": lk.theta,
            "limits": lk.limits,
            "mass": lk.mass,
            "com": lk.com,
            "inertia": lk.inertia,
            "motor_inertia": lk.motor.inertia,
            "gear_ratio": lk.motor.gear_ratio,
            "viscous": lk.motor.viscous,
            "coulomb": lk.motor.coulomb,
        }
        for lk in desc.links
    ]


def mismatches(name: str, desc: RobotDescription) -> list[str]:
    """Every field of the description that is not exactly what robots/<name>/README.md prints."""
    expected = expected_links(name)
    actual = actual_links(desc)
    if len(actual) != len(expected):
        return [f"{name}: {len(actual)} links in the description, {len(expected)} rows in the README"]
    out = []
    for i, (exp, got) in enumerate(zip(expected, actual, strict=True), start=1):
        for key, value in exp.items():
            if got[key] != value:  # exact: floats from the same decimal text are equal, others are not
                out.append(f"{name} link {i} {key}: README {value!r}, description {got[key]!r}")
    return out


def yaml_dict(name: str) -> dict[str, Any]:
    data = yaml.safe_load((ROBOTS_DIR / name / f"{name}.yaml").read_text())
    assert isinstance(data, dict)
    return data


# ---- the tests -------------------------------------------------------------------------------------
def test_every_shipped_robot_is_checked() -> None:
    assert SHIPPED == ["panda", "puma560", "stanford"]
    for name in SHIPPED:
        assert "## Sources" in readme(name), f"robots/{name}/README.md names no sources"
    for name, test in DERIVED.items():
        assert name in available_robots() and test in readme(name), f"robots/{name}/README.md names no check"


@pytest.mark.parametrize("name", SHIPPED)
def test_description_carries_the_readme_table_exactly(name: str) -> None:
    """DH rows, joint limits, masses, centres of mass, inertias and actuators equal the README's table."""
    desc = nasrem.load_robot(name).description
    assert desc is not None
    assert mismatches(name, desc) == []


@pytest.mark.parametrize("name", SHIPPED)
def test_base_tool_and_gravity_are_the_readme_values(name: str) -> None:
    desc = nasrem.load_robot(name).description
    assert desc is not None
    q = quantities(name)
    base = pose_from_xyz_rpy(np.array(numbers(q["base xyz [m]"])), np.array(numbers(q["base rpy [rad]"])))
    tool = pose_from_xyz_rpy(np.array(numbers(q["tool xyz [m]"])), np.array(numbers(q["tool rpy [rad]"])))
    assert np.array_equal(desc.T_world_base, base)
    assert np.array_equal(desc.T_flange_tool, tool)
    assert desc.gravity == numbers(q["gravity [m/s^2]"])


def test_the_check_fails_on_the_old_rounded_panda_masses() -> None:
    """panda.yaml used to carry five masses rounded from Gaz et al.'s; each one is caught."""
    data = yaml_dict("panda")
    old = {0: 4.97068, 2: 3.2286, 3: 3.5879, 4: 1.22595, 5: 1.66656}
    for i, m in old.items():
        data["links"][i]["mass"] = m
    found = mismatches("panda", RobotDescription.from_dict(data))
    assert [line.split(":")[0] for line in found] == [f"panda link {i + 1} mass" for i in old]


@pytest.mark.parametrize(
    ("name", "mutate", "field"),
    [
        # the source's centre of mass of link 7 taken literally, without the documented frame change
        ("panda", lambda d: d["links"][6]["com"].__setitem__(2, 0.061597), "link 7 com"),
        ("panda", lambda d: d["links"][1].__setitem__("alpha", -1.5708), "link 2 alpha"),  # printed, not -π/2
        ("panda", lambda d: d["links"][3]["inertia"].__setitem__(5, -0.00133), "link 4 inertia"),
        ("puma560", lambda d: d["links"][2]["motor"].__setitem__("gear_ratio", -53.706), "link 3 gear_ratio"),
        ("puma560", lambda d: d["links"][0].__setitem__("mass", 0.0), "link 1 mass"),  # deviation is pinned
        ("stanford", lambda d: d["links"][2].__setitem__("limits", [0.3048, 1.2]), "link 3 limits"),
        ("stanford", lambda d: d["links"][0].__setitem__("mass", 9.29), "link 1 mass"),  # kinematics only
    ],
)
def test_the_check_fails_on_a_changed_number(name: str, mutate: Any, field: str) -> None:
    data = copy.deepcopy(yaml_dict(name))
    mutate(data)
    found = mismatches(name, RobotDescription.from_dict(data))
    assert [line.split(":")[0] for line in found] == [f"{name} {field}"]


def test_parser_reads_header_separator_rows() -> None:
    text = "intro\n\n| i | x [m] | y |\n|---|:---:|---|\n| 1 | 0.5 | a \\| b |\n| 2 | -3e-05 | c |\nafter\n"
    (table,) = parse_tables(text)
    assert table.header == ("i", "x [m]", "y")
    assert table.records() == [{"i": "1", "x": "0.5", "y": "a \\| b"}, {"i": "2", "x": "-3e-05", "y": "c"}]
    assert number("-π/4") == -math.pi / 4 and number("4.970684") == 4.970684
    assert alpha_value("-1.5708") == -math.pi / 2 and alpha_value("1.571") == math.pi / 2
    assert alpha_value("0") == 0.0 and alpha_value("1.5707") == 1.5707  # not π/2 to its digits
    with pytest.raises(ValueError, match="2 cells"):
        parse_tables("| a | b | c |\n|---|---|---|\n| 1 | 2 |\n")
