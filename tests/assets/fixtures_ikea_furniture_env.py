"""Fixture in the IKEA Furniture Assembly Environment's ``objects/`` layout (2 objects)::

    objects/table_fixture_0001.xml     table, product 'fixture': a top and two legs; each leg
                                       file lies along x, scaled, stood up by its geom quat
                                       and turned by its body quat (unnormalized, as in the
                                       environment's files); collision boxes, sites, welds
    objects/swivel_chair_0002.xml      chair, no product: a base body of two mesh geoms (one
                                       part 'foot+column') holding a nested seat body

STL files: binary, except the seat (ASCII). The source root is the folder above ``objects/``.
"""

from __future__ import annotations

from pathlib import Path

from tests.assets.fixtures_folder import box, write_mesh

TABLE_XML = """\
<mujoco model="table_fixture_0001">
  <custom><numeric data="0 0 0 1 0 0 0" name="0_part0_initpos" /></custom>
  <asset>
    <mesh file="table_fixture_0001/leg1.stl" name="part0" scale="0.002 0.002 0.002" />
    <mesh file="table_fixture_0001/leg2.stl" name="part1" scale="0.002 0.002 0.002" />
    <mesh file="table_fixture_0001/top.stl" name="part2" scale="0.001 0.001 0.001" />
  </asset>
  <equality>
    <weld active="false" body1="0_part0" body2="2_part2" />
    <weld active="false" body1="1_part1" body2="2_part2" />
  </equality>
  <worldbody>
    <body name="0_part0" pos="-0.25 -0.15 0.4" quat="0.7 0 0 0.7">
      <geom density="5" name="noviz_collision_0_part0" pos="0 0 -0.2" size="0.02 0.02 0.2" type="box" />
      <geom mesh="part0" name="0_part0_mesh" pos="0 0 -0.2" quat="0.7071 0 0.7071 0" type="mesh" />
      <site name="leg-top,conn_site1" pos="0 0 0" size="0.01" />
    </body>
    <body name="1_part1" pos="0.25 0.15 0.4" quat="1 0 0 0">
      <geom mesh="part1" name="1_part1_mesh" pos="0 0 -0.2" quat="0.7071 0 0.7071 0" type="mesh" />
      <geom density="5" name="noviz_collision_1_part1" pos="0 0 -0.2" size="0.02 0.02 0.2" type="box" />
    </body>
    <body name="2_part2" pos="0 0 0.42">
      <geom mesh="part2" name="2_part2_mesh" type="mesh" />
      <geom density="50" name="noviz_collision_2_part2" size="0.3 0.2 0.02" type="box" />
      <site name="top-leg,conn_site1" pos="-0.25 -0.15 -0.02" size="0.01" />
    </body>
  </worldbody>
  <actuator /><sensor /><contact /><default />
</mujoco>
"""

CHAIR_XML = """\
<mujoco model="swivel_chair_0002">
  <asset>
    <mesh file="swivel_chair_0002/foot.stl" name="foot" scale="0.001 0.001 0.001" />
    <mesh file="swivel_chair_0002/column.stl" name="column" scale="0.001 0.001 0.001" />
    <mesh file="swivel_chair_0002/seat.stl" name="seat" scale="0.001 0.001 0.001" />
  </asset>
  <equality><weld body1="1_base" body2="2_seat" /></equality>
  <worldbody>
    <body name="1_base" pos="0.1 0 0">
      <geom mesh="foot" name="1_base_foot" pos="0 0 0.025" type="mesh" />
      <geom mesh="column" name="1_base_column" pos="0 0 0.25" type="mesh" />
      <geom name="noviz_collision_1_base" size="0.25 0.025" type="cylinder" />
      <body name="2_seat" pos="0 0 0.475">
        <geom mesh="seat" name="2_seat_mesh" type="mesh" />
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def write_model(objects: Path, name: str, xml: str, meshes: dict[str, object]) -> Path:
    """``objects/<name>.xml`` holding ``xml`` and ``objects/<name>/<file>`` per mesh of
    ``meshes`` (file name with suffix -> trimesh mesh); returns the XML's path."""
    for file, mesh in meshes.items():
        write_mesh(objects / name / file, mesh)
    path = objects / f"{name}.xml"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(xml)
    return path


def write_table(objects: Path) -> Path:
    """The table model: legs 200 x 20 x 20 file units along x (0.4 m tall once placed), top
    600 x 400 x 40 (metres: z from 0.40 to 0.44)."""
    leg = box((200.0, 20.0, 20.0), (0.0, 0.0, 0.0))
    return write_model(
        objects,
        "table_fixture_0001",
        TABLE_XML,
        {"leg1.stl": leg, "leg2.stl": leg, "top.stl": box((600.0, 400.0, 40.0), (0.0, 0.0, 0.0))},
    )


def write_chair(objects: Path) -> Path:
    """The swivel chair: foot z 0..0.05 m, column 0.05..0.45, seat 0.45..0.5 (ASCII STL)."""
    path = write_model(
        objects,
        "swivel_chair_0002",
        CHAIR_XML,
        {
            "foot.stl": box((500.0, 500.0, 50.0), (0.0, 0.0, 0.0)),
            "column.stl": box((60.0, 60.0, 400.0), (0.0, 0.0, 0.0)),
        },
    )
    seat = box((450.0, 450.0, 50.0), (0.0, 0.0, 0.0)).export(file_type="stl_ascii")
    (objects / "swivel_chair_0002" / "seat.stl").write_text(seat)
    return path


def build(root: Path) -> dict:
    write_table(root / "objects")
    write_chair(root / "objects")
    return {"options": {}, "objects": 2}
