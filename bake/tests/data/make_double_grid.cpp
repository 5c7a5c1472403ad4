// Writes double_density.vdb: a small double-precision density grid (Tree_double_5_4_3), as
// third-party exporters write them, for bake/tests/ingest.rs (vdb_double_grid_fixture).
// pyopenvdb (Debian python3-openvdb 10.0) has no DoubleGrid, hence C++. Build and run
// (Debian: apt-get install libopenvdb-dev libboost-dev libtbb-dev):
//   g++ -std=c++17 -O1 make_double_grid.cpp -o /tmp/make_double_grid -lopenvdb -ltbb -lImath-3_1
//   /tmp/make_double_grid double_density.vdb
//   /tmp/make_double_grid double_density_b.vdb 2   (values x 2: a second, different frame)
// Contents: background 0; voxel (x, y, z) for 0 <= x < 12, 0 <= y < 6, 0 <= z < 4 (offset by
// (-3, 2, 5)) holds 0.001 * (1 + x + 12 y + 72 z) (a value no f32 rounds to exactly, so the
// test checks the f64 -> f32 conversion); one active tile (8^3 at (16, 0, 0)) holds 0.5;
// an inactive root tile at (8192, 0, 0) holds 7; a UniformScaleTranslateMap with voxel size
// 0.25 and translation (0.5, -1, 2).
#include <openvdb/openvdb.h>
#include <openvdb/io/File.h>
#include <cstdlib>

int main(int argc, char** argv) {
    if (argc != 2 && argc != 3) return 2;
    const double k = argc == 3 ? std::atof(argv[2]) : 1.0;
    openvdb::initialize();
    auto grid = openvdb::DoubleGrid::create(0.0);
    grid->setName("density");
    auto acc = grid->getAccessor();
    for (int z = 0; z < 4; ++z)
        for (int y = 0; y < 6; ++y)
            for (int x = 0; x < 12; ++x)
                acc.setValue(openvdb::Coord(x - 3, y + 2, z + 5),
                             k * 0.001 * (1 + x + 12 * y + 72 * z));
    grid->tree().addTile(1, openvdb::Coord(16, 0, 0), k * 0.5, true);
    // An inactive root tile (ignored by the reader, but its 8-byte value must be parsed).
    grid->tree().addTile(3, openvdb::Coord(8192, 0, 0), 7.0, false);
    auto xf = openvdb::math::Transform::createLinearTransform(0.25);
    xf->postTranslate(openvdb::Vec3d(0.5, -1.0, 2.0));
    grid->setTransform(xf);
    grid->setGridClass(openvdb::GRID_FOG_VOLUME);
    openvdb::io::File file(argv[1]);
    file.write({grid});
    file.close();
    return 0;
}
