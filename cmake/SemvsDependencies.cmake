# Every dependency is a Debian 12 package (scripts/install-deps.sh installs them).
# visp_mbt: its tracker configuration parser reads the <camera> of ViSP tracker files (calibration/camera_file.hpp).
find_package(VISP 3.5 REQUIRED COMPONENTS visp_core visp_vision visp_visual_features visp_io visp_vs visp_robot visp_mbt)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs calib3d)
find_package(Ceres 2 REQUIRED)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
