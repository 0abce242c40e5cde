// Writes small synthetic CIL NeXus (HDF5) files with libhdf5 in
// NEXUSDataWriter's layout for the tests: a 2D cone-beam acquisition whose
// datasets and attributes can each be left out, and an ImageData
// reconstruction.
#pragma once

#include <hdf5.h>

#include <array>
#include <cstdint>
#include <filesystem>
#include <map>
#include <set>
#include <string>
#include <vector>

namespace dxct::test_support {

// A CIL 2D cone-beam acquisition (or reconstruction) file. Every dataset and
// attribute can be left out (`skip`) to test the refusals.
struct NexusFile {
  int64_t channels = 3, angles = 4, detectors = 6;
  std::vector<float> angles_rad{0.0f, 0.5f, 1.0f, 2.0f};
  std::array<float, 2> source{0.0f, 100.0f}, detector{0.0f, -200.0f}, direction{1.0f, 0.0f}, axis{0.0f, 0.0f};
  float pixel = 0.4f;
  std::map<std::string, std::string> strings{{"data_type", "AcquisitionData"}, {"dimension", "2D"},
                                             {"geometry", "cone"}, {"dim0", "channel"},
                                             {"dim1", "angle"}, {"dim2", "horizontal"},
                                             {"panel_origin", "bottom-left"}};
  std::set<std::string> skip;
  std::string angle_unit = "radian";

  // data[c][a][d] = 100 c + 10 a + d
  static float value(int64_t c, int64_t a, int64_t d) { return static_cast<float>(100 * c + 10 * a + d); }

  void write(const std::filesystem::path& path) const {
    const hid_t f = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
    const hid_t lcpl = H5Pcreate(H5P_LINK_CREATE);
    H5Pset_create_intermediate_group(lcpl, 1);
    if (!skip.count("data")) {
      std::vector<float> data;
      for (int64_t c = 0; c < channels; ++c)
        for (int64_t a = 0; a < angles; ++a)
          for (int64_t d = 0; d < detectors; ++d) data.push_back(value(c, a, d));
      const hsize_t dims[3] = {static_cast<hsize_t>(channels), static_cast<hsize_t>(angles),
                               static_cast<hsize_t>(detectors)};
      const hid_t ds = dataset(f, lcpl, "entry1/tomo_entry/data/data", 3, dims, data.data());
      for (const auto& [k, v] : strings) {
        if (!skip.count(k)) string_attribute(ds, k, v);
      }
      if (!skip.count("num_pixels_h")) number_attribute(ds, "num_pixels_h", static_cast<double>(detectors), H5T_NATIVE_INT64);
      if (!skip.count("pixel_size_h")) number_attribute(ds, "pixel_size_h", pixel, H5T_NATIVE_FLOAT);
      if (!skip.count("num_channels")) number_attribute(ds, "num_channels", static_cast<double>(channels), H5T_NATIVE_INT64);
      H5Dclose(ds);
    }
    if (!skip.count("angles")) {
      const hsize_t n = angles_rad.size();
      const hid_t ds = dataset(f, lcpl, "entry1/tomo_entry/config/angles", 1, &n, angles_rad.data());
      string_attribute(ds, "angle_unit", angle_unit);
      number_attribute(ds, "initial_angle", 0.0, H5T_NATIVE_FLOAT);
      H5Dclose(ds);
    }
    xy(f, lcpl, "entry1/tomo_entry/config/source/position", source);
    xy(f, lcpl, "entry1/tomo_entry/config/detector/position", detector);
    xy(f, lcpl, "entry1/tomo_entry/config/detector/direction_x", direction);
    xy(f, lcpl, "entry1/tomo_entry/config/rotation_axis/position", axis);
    H5Pclose(lcpl);
    H5Fclose(f);
  }

  hid_t dataset(hid_t f, hid_t lcpl, const std::string& path, int rank, const hsize_t* dims, const float* v) const {
    const hid_t space = H5Screate_simple(rank, dims, nullptr);
    const hid_t ds = H5Dcreate2(f, path.c_str(), H5T_IEEE_F32LE, space, lcpl, H5P_DEFAULT, H5P_DEFAULT);
    H5Dwrite(ds, H5T_NATIVE_FLOAT, H5S_ALL, H5S_ALL, H5P_DEFAULT, v);
    H5Sclose(space);
    return ds;
  }
  void xy(hid_t f, hid_t lcpl, const std::string& path, const std::array<float, 2>& v) const {
    if (skip.count(path.substr(path.find("config/") + 7))) return;
    const hsize_t n = 2;
    H5Dclose(dataset(f, lcpl, path, 1, &n, v.data()));
  }
  // h5py's way: variable-length UTF-8 strings.
  static void string_attribute(hid_t obj, const std::string& name, const std::string& value) {
    const hid_t type = H5Tcopy(H5T_C_S1);
    H5Tset_size(type, H5T_VARIABLE);
    H5Tset_cset(type, H5T_CSET_UTF8);
    const hid_t space = H5Screate(H5S_SCALAR);
    const hid_t a = H5Acreate2(obj, name.c_str(), type, space, H5P_DEFAULT, H5P_DEFAULT);
    const char* p = value.c_str();
    H5Awrite(a, type, &p);
    H5Aclose(a);
    H5Sclose(space);
    H5Tclose(type);
  }
  static void number_attribute(hid_t obj, const std::string& name, double value, hid_t file_type) {
    const hid_t space = H5Screate(H5S_SCALAR);
    const hid_t a = H5Acreate2(obj, name.c_str(), file_type, space, H5P_DEFAULT, H5P_DEFAULT);
    H5Awrite(a, H5T_NATIVE_DOUBLE, &value);
    H5Aclose(a);
    H5Sclose(space);
  }
};

// A CIL ImageData reconstruction [ny][nx] of `values` (row-major, ny * nx).
inline void write_nexus_image(const std::filesystem::path& path, int64_t ny, int64_t nx, double voxel,
                              const std::vector<float>& values) {
  const hid_t f = H5Fcreate(path.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  const hid_t lcpl = H5Pcreate(H5P_LINK_CREATE);
  H5Pset_create_intermediate_group(lcpl, 1);
  const hsize_t dims[2] = {static_cast<hsize_t>(ny), static_cast<hsize_t>(nx)};
  NexusFile writer;
  const hid_t ds = writer.dataset(f, lcpl, "entry1/tomo_entry/data/data", 2, dims, values.data());
  NexusFile::string_attribute(ds, "data_type", "ImageData");
  NexusFile::string_attribute(ds, "dim0", "horizontal_y");
  NexusFile::string_attribute(ds, "dim1", "horizontal_x");
  NexusFile::number_attribute(ds, "voxel_num_x", static_cast<double>(nx), H5T_NATIVE_INT64);
  NexusFile::number_attribute(ds, "voxel_num_y", static_cast<double>(ny), H5T_NATIVE_INT64);
  NexusFile::number_attribute(ds, "voxel_size_x", voxel, H5T_NATIVE_FLOAT);
  NexusFile::number_attribute(ds, "voxel_size_y", voxel, H5T_NATIVE_FLOAT);
  NexusFile::number_attribute(ds, "center_x", 0, H5T_NATIVE_INT64);
  NexusFile::number_attribute(ds, "center_y", 0, H5T_NATIVE_INT64);
  H5Dclose(ds);
  H5Pclose(lcpl);
  H5Fclose(f);
}

}  // namespace dxct::test_support
