#include "ekfslam/io/victoria_park.hpp"

#include <fmt/format.h>

#include <algorithm>
#include <cstdint>
#include <numbers>

#include "ekfslam/io/data_file_reader.hpp"

namespace ekfslam {
namespace {

namespace fs = std::filesystem;

// Division rather than * 1e-3: 21940 / 1000.0 is the double nearest 21.94.
constexpr double kMillisecondsPerSecond = 1000.0;

int kind_order(VictoriaEvent::Kind kind) {
  switch (kind) {
    case VictoriaEvent::Kind::kOdometry:
      return 0;
    case VictoriaEvent::Kind::kScan:
      return 1;
    case VictoriaEvent::Kind::kGps:
      return 2;
  }
  return 3;
}

}  // namespace

std::vector<VictoriaDeadReckoning> read_victoria_dead_reckoning(const fs::path& file) {
  DataFileReader reader(file);
  std::vector<VictoriaDeadReckoning> rows;
  while (reader.next_row()) {
    reader.require_field_count(3, "time_ms speed steering");
    VictoriaDeadReckoning row;
    row.time = reader.number(0, "time [ms]") / kMillisecondsPerSecond;
    row.speed = reader.number(1, "speed [m/s]");
    row.steering = reader.number(2, "steering [rad]");
    if (!rows.empty()) reader.require_not_before(row.time, rows.back().time, "time [s]");
    rows.push_back(row);
  }
  if (rows.empty()) reader.fail_empty("dead-reckoning rows");
  return rows;
}

std::vector<VictoriaLaserScan> read_victoria_tree_detections(const fs::path& file) {
  DataFileReader reader(file);
  std::vector<VictoriaLaserScan> scans;
  while (reader.next_row()) {
    if (reader.field_count() < 2) {
      reader.fail(fmt::format("expected at least 2 fields (time_ms n, then n triples range "
                              "bearing radius), found {}",
                              reader.field_count()));
    }
    VictoriaLaserScan scan;
    scan.time = reader.number(0, "time [ms]") / kMillisecondsPerSecond;
    const std::int64_t count = reader.integer(1, "number of trees");
    if (count < 0) reader.fail(fmt::format("column 2 (number of trees): {} is negative", count));
    // Compare before multiplying, so a huge count cannot overflow.
    const std::size_t triples = (reader.field_count() - 2) / 3;
    if (static_cast<std::uint64_t>(count) != triples || (reader.field_count() - 2) % 3 != 0) {
      reader.fail(fmt::format("{} tree(s) announced: expected 2 + 3 x {} fields (time_ms n, then n "
                              "triples range bearing radius), found {}",
                              count, count, reader.field_count()));
    }
    scan.trees.reserve(triples);
    for (std::size_t k = 0; k < triples; ++k) {
      const std::size_t column = 2 + 3 * k;
      VictoriaTreeDetection tree;
      tree.range = reader.number(column, fmt::format("tree {} range", k + 1));
      tree.scanner_bearing = reader.number(column + 1, fmt::format("tree {} bearing", k + 1));
      tree.radius = reader.number(column + 2, fmt::format("tree {} radius", k + 1));
      if (!(tree.range > 0.0)) {
        reader.fail(fmt::format("column {} (tree {} range): {} is not positive", column + 1, k + 1,
                                tree.range));
      }
      if (tree.scanner_bearing < -kVictoriaBearingTolerance ||
          tree.scanner_bearing > std::numbers::pi + kVictoriaBearingTolerance) {
        reader.fail(fmt::format(
            "column {} (tree {} bearing): {} rad is outside the 0..pi scan (degrees instead of "
            "radians?)",
            column + 2, k + 1, tree.scanner_bearing));
      }
      if (tree.radius < 0.0) {
        reader.fail(fmt::format("column {} (tree {} radius): {} is negative", column + 3, k + 1,
                                tree.radius));
      }
      tree.bearing = victoria_body_bearing(tree.scanner_bearing);
      scan.trees.push_back(tree);
    }
    if (!scans.empty()) reader.require_not_before(scan.time, scans.back().time, "time [s]");
    scans.push_back(std::move(scan));
  }
  if (scans.empty()) reader.fail_empty("laser scans");
  return scans;
}

std::vector<VictoriaGpsFix> read_victoria_gps(const fs::path& file) {
  DataFileReader reader(file);
  std::vector<VictoriaGpsFix> rows;
  while (reader.next_row()) {
    reader.require_field_count(3, "time_ms x y");
    VictoriaGpsFix row;
    row.time = reader.number(0, "time [ms]") / kMillisecondsPerSecond;
    row.position = {reader.number(1, "x [m]"), reader.number(2, "y [m]")};
    if (!rows.empty()) reader.require_not_before(row.time, rows.back().time, "time [s]");
    rows.push_back(row);
  }
  if (rows.empty()) reader.fail_empty("GPS fixes");
  return rows;
}

VictoriaParkData read_victoria_park(const fs::path& directory) {
  VictoriaParkData data;
  data.dead_reckoning = read_victoria_dead_reckoning(directory / "txt" / "aa3_dr.txt");
  data.scans = read_victoria_tree_detections(directory / "txt" / "laser_tree_detections_ningwak.txt");
  data.gps = read_victoria_gps(directory / "txt" / "aa3_gpsx.txt");
  return data;
}

std::vector<VictoriaEvent> victoria_event_stream(const VictoriaParkData& data) {
  std::vector<VictoriaEvent> events;
  events.reserve(data.dead_reckoning.size() + data.scans.size() + data.gps.size());
  for (const VictoriaDeadReckoning& row : data.dead_reckoning) {
    VictoriaEvent event;
    event.time = row.time;
    event.kind = VictoriaEvent::Kind::kOdometry;
    event.odometry = {row.speed, row.steering};
    events.push_back(std::move(event));
  }
  for (const VictoriaLaserScan& scan : data.scans) {
    VictoriaEvent event;
    event.time = scan.time;
    event.kind = VictoriaEvent::Kind::kScan;
    event.scan = scan.trees;
    events.push_back(std::move(event));
  }
  for (const VictoriaGpsFix& fix : data.gps) {
    VictoriaEvent event;
    event.time = fix.time;
    event.kind = VictoriaEvent::Kind::kGps;
    event.gps = fix.position;
    events.push_back(std::move(event));
  }
  // Stable: each stream is already in time order and keeps its order at equal times.
  std::stable_sort(events.begin(), events.end(), [](const VictoriaEvent& a, const VictoriaEvent& b) {
    if (a.time != b.time) return a.time < b.time;
    return kind_order(a.kind) < kind_order(b.kind);
  });
  return events;
}

}  // namespace ekfslam
