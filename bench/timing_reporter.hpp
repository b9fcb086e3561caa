#pragma once
// A console reporter that also keeps each benchmark's CPU time, so a bench can print
// ratios against a baseline measured in the same process (never absolute figures
// from another run). Shared by the bench_*.cpp programs.

#include <benchmark/benchmark.h>

#include <cmath>
#include <map>
#include <string>
#include <vector>

namespace ekfslam::bench {

class TimingReporter : public benchmark::ConsoleReporter {
 public:
  void ReportRuns(const std::vector<Run>& runs) override {
    ConsoleReporter::ReportRuns(runs);
    for (const auto& run : runs) {
      // With --benchmark_repetitions the median is the figure; otherwise the one run.
      const bool median = run.run_type == Run::RT_Aggregate && run.aggregate_name == "median";
      if (!(median || run.run_type == Run::RT_Iteration)) continue;
      const std::string key = run.run_name.args.empty()
                                  ? run.run_name.function_name
                                  : run.run_name.function_name + "/" + run.run_name.args;
      // CPU time: the benchmarks are single-threaded, and CPU time is robust to a busy
      // machine. In the benchmark's own time unit.
      times_[key] = run.GetAdjustedCPUTime();
      for (const auto& [name, counter] : run.counters) counters_[key][name] = counter.value;
    }
  }

  /// CPU time of "BM_Name" or "BM_Name/arg" in its time unit; NaN if it did not run.
  double cpu_time(const std::string& name) const {
    const auto it = times_.find(name);
    return it == times_.end() ? std::nan("") : it->second;
  }
  /// A user counter of that benchmark; NaN if absent.
  double counter(const std::string& name, const std::string& counter_name) const {
    const auto it = counters_.find(name);
    if (it == counters_.end()) return std::nan("");
    const auto c = it->second.find(counter_name);
    return c == it->second.end() ? std::nan("") : c->second;
  }

 private:
  std::map<std::string, double> times_;
  std::map<std::string, std::map<std::string, double>> counters_;
};

}  // namespace ekfslam::bench
