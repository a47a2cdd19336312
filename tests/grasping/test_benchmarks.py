"""The BENCHMARKS.md section writer every bench script uses."""

import pytest

from grasping.benchmarks import machine, write_section


def test_section_is_created_replaced_and_appended_leaving_the_others_alone(tmp_path):
    path = tmp_path / "BENCHMARKS.md"
    write_section(path, "## Grasp generation\n\nnew numbers\n")
    assert path.read_text() == "# Benchmarks\n\n## Grasp generation\n\nnew numbers\n"
    path.write_text("# Benchmarks\n\n## Simulation\n\nsim numbers\n\n## Grasp generation\n\nold\n\n"
                    "## Planning\n\nplan\n")
    write_section(path, "## Grasp generation\n\nnew numbers\n\n\n")
    assert path.read_text() == ("# Benchmarks\n\n## Simulation\n\nsim numbers\n\n## Grasp generation\n\n"
                                "new numbers\n\n## Planning\n\nplan\n")
    write_section(path, "## Planning\n\nplan 2")  # the last section, no trailing newline given
    assert path.read_text().endswith("new numbers\n\n## Planning\n\nplan 2\n")
    write_section(path, "## Training\n\ntrain")
    text = path.read_text()
    assert text.endswith("## Planning\n\nplan 2\n\n## Training\n\ntrain\n")
    assert text.count("## ") == 4
    # a heading that only starts like another one is a different section
    write_section(path, "## Plan\n\nx")
    assert "## Planning\n\nplan 2\n" in path.read_text() and path.read_text().endswith("## Plan\n\nx\n")


def test_section_needs_a_heading(tmp_path):
    with pytest.raises(ValueError, match="## "):
        write_section(tmp_path / "B.md", "no heading\n")


def test_machine_names_cores_and_python():
    text = machine()
    assert " cores, Python 3." in text and "load" in text
