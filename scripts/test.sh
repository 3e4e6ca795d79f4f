#!/usr/bin/env bash
# The whole test suite: installs what is missing, then runs four passes, each in its own build folder:
#   1. normal      build/            Release, every ctest test (labels unit, regression, slow)
#   2. asan-ubsan  build-asan-ubsan/ AddressSanitizer + UndefinedBehaviorSanitizer, label unit
#   3. tsan        build-tsan/       ThreadSanitizer, the concurrency tests (ctest -R Concurrency)
#   4. fuzz        build-fuzz/       clang + libFuzzer, label fuzz: each target for a bounded time
# A sanitizer report or a fuzzer finding fails its test. Options (for developers; CI runs them all):
#   --quick              the normal pass only
#   --skip-asan, --skip-tsan, --skip-fuzz
#   --sanitize LIST      only one sanitizer pass: address,undefined or thread (other lists work too, in
#                        build-<names>/); with ctest arguments after it, those select the tests
#   --fuzz               only the fuzz pass
# Other arguments go to ctest of the normal pass (e.g. -L unit), or of the --sanitize pass.
set -euo pipefail
cd "$(dirname "$0")/.."
root=$(pwd)
jobs=${SEMVS_JOBS:-$(nproc)}

run_normal=1 run_asan=1 run_tsan=1 run_fuzz=1
sanitize_list=
ctest_args=()
while [ $# -gt 0 ]; do
  case "$1" in
    --quick) run_asan=0 run_tsan=0 run_fuzz=0 ;;
    --skip-asan) run_asan=0 ;;
    --skip-tsan) run_tsan=0 ;;
    --skip-fuzz) run_fuzz=0 ;;
    --fuzz) run_normal=0 run_asan=0 run_tsan=0 run_fuzz=1 ;;
    --sanitize)
      [ $# -ge 2 ] || { echo "test.sh: --sanitize needs a list, e.g. address,undefined or thread" >&2; exit 2; }
      sanitize_list=$2
      run_normal=0 run_asan=0 run_tsan=0 run_fuzz=0
      shift ;;
    --sanitize=*) sanitize_list=${1#--sanitize=}; run_normal=0 run_asan=0 run_tsan=0 run_fuzz=0 ;;
    *) ctest_args+=("$1") ;;
  esac
  shift
done

# Sanitizer run-time options: stop at the first report with a non-zero exit (so the test fails), symbolized
# stacks. Suppressions live beside this script, each entry with the reason it is third-party.
export ASAN_OPTIONS=${ASAN_OPTIONS:-abort_on_error=1:detect_leaks=1:check_initialization_order=1:strict_string_checks=1:symbolize=1}
export UBSAN_OPTIONS=${UBSAN_OPTIONS:-halt_on_error=1:abort_on_error=1:print_stacktrace=1:symbolize=1}
export LSAN_OPTIONS=${LSAN_OPTIONS:-suppressions=$root/scripts/sanitizers/lsan.supp:print_suppressions=0}
export TSAN_OPTIONS=${TSAN_OPTIONS:-halt_on_error=1:abort_on_error=1:second_deadlock_stack=1:suppressions=$root/scripts/sanitizers/tsan.supp}
if command -v llvm-symbolizer > /dev/null; then
  export ASAN_SYMBOLIZER_PATH=${ASAN_SYMBOLIZER_PATH:-$(command -v llvm-symbolizer)}
fi

pass_header() {  # NAME WHAT
  pass_start=$(date +%s)
  pass_name=$1
  echo
  echo "==== test.sh pass: $1 ($2) ===="
}
pass_footer() {  # NAME
  echo "==== test.sh pass: $1 passed in $(($(date +%s) - pass_start)) s ===="
}
# timed STEP COMMAND...: runs COMMAND and keeps "pass step: seconds" for the summary at the end, so that a
# run's time can be read per build and per test step (docs/fuzzing.md, "Build time").
summary=()
timed() {
  local step=$1 start rc=0
  shift
  start=$(date +%s)
  "$@" || rc=$?
  summary+=("${pass_name:-setup} $step: $(($(date +%s) - start)) s$([ $rc = 0 ] || echo " (failed, exit $rc)")")
  return $rc
}
print_summary() {
  echo
  echo "==== test.sh summary (seconds per step; total $(($(date +%s) - script_start)) s) ===="
  printf '  %s\n' "${summary[@]}"
}
script_start=$(date +%s)

# Unit test programs (tests/MODULE/NAME_test.cpp, not _regression or _slow) and the tools the CLI tests run.
unit_targets() {
  find tests -name '*_test.cpp' ! -name '*_regression_test.cpp' ! -name '*_slow_test.cpp' -printf '%f\n' |
    sed 's/\.cpp$//' | sort
  find apps -maxdepth 1 -name 'semvs-*.cpp' -printf '%f\n' | sed 's/\.cpp$//' | sort
}
# The libFuzzer targets (tests/fuzz/NAME_fuzz.cpp): the fuzz pass builds these and what they link only.
fuzz_targets() {
  find tests/fuzz -maxdepth 1 -name '*_fuzz.cpp' -printf '%f\n' | sed 's/\.cpp$//' | sort
}
# The test programs that hold the concurrency suites.
concurrency_targets() {
  grep -rlE '^TEST(_F|_P)?\(Concurrency' tests --include='*_test.cpp' | xargs -r -n1 basename | sed 's/\.cpp$//'
}

# The ASan + UBSan and TSan passes compile with precompiled headers (SEMVS_PCH, on by default:
# cmake/SemvsTargetDefaults.cmake), which cut a from-scratch build by about a quarter (docs/fuzzing.md, "Build
# time"); the fuzz pass, which builds four modules only, without them.
# configure DIR COMPILER SANITIZER_FLAGS EXTRA_CMAKE_ARGS...
configure() {
  local dir=$1 cxx=$2 flags=$3
  shift 3
  # -O1 with line tables: reports name the line, and a sanitizer build stays quick to compile.
  mkdir -p "$dir"
  # A folder configured with another compiler (an older test.sh used GCC for ASan) starts afresh: CMake does
  # not switch the compiler of a cache.
  if [ -f "$dir/CMakeCache.txt" ] && ! grep -qx "CMAKE_CXX_COMPILER:[A-Z]*=$(command -v "$cxx")" "$dir/CMakeCache.txt" &&
    ! grep -qx "CMAKE_CXX_COMPILER:[A-Z]*=$cxx" "$dir/CMakeCache.txt"; then
    rm -rf "$dir/CMakeCache.txt" "$dir/CMakeFiles"
  fi
  cmake -S . -B "$dir" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER="$cxx" \
    "-DCMAKE_CXX_FLAGS_RELWITHDEBINFO=-O1 -g1 -DNDEBUG" \
    "-DCMAKE_CXX_FLAGS=$flags -fno-omit-frame-pointer" \
    "-DCMAKE_EXE_LINKER_FLAGS=$flags" "-DCMAKE_SHARED_LINKER_FLAGS=$flags" \
    -DSEMVS_BUILD_BENCH=OFF "$@" > "$dir/configure.log" || { cat "$dir/configure.log"; exit 1; }
}

# The builds of the sanitizer and fuzz passes. They run one after the other in the background, at the lowest
# CPU priority, from the moment the normal build is done: the normal pass's tests leave CPU idle (waits on
# sockets, timeouts and frame times, the last long test alone on one core), and the builds take it without
# slowing the tests (nice 19 against 0). Each pass waits for its own build before its tests.
# The compiler of a sanitizer build: clang when it is there (install-deps.sh installs it for the fuzz pass),
# except for ThreadSanitizer. Clang compiles this code under ASan + UBSan in about two thirds of GCC's CPU
# time, and that build is the run's critical path (docs/fuzzing.md, "Build time"). -Wno-pass-failed: under
# the sanitizers clang cannot vectorize the `omp simd` loops and says so for each, which is no finding.
sanitizer_cxx() {  # LIST
  case ",$1," in
    *,thread,*) echo c++ ;;
    *) if command -v clang++ > /dev/null; then echo clang++; else echo c++; fi ;;
  esac
}
sanitizer_flags() {  # LIST CXX
  local flags="-fsanitize=$1"
  case ",$1," in *,undefined,*) flags="$flags -fno-sanitize-recover=all" ;; esac
  [ "$2" != clang++ ] || flags="$flags -Wno-pass-failed"
  echo "$flags"
}
build_asan() {
  local cxx
  cxx=$(sanitizer_cxx address,undefined)
  configure build-asan-ubsan "$cxx" "$(sanitizer_flags address,undefined "$cxx")"
  # shellcheck disable=SC2046
  cmake --build build-asan-ubsan -j "$jobs" --target semvs $(unit_targets)
}
build_tsan() {
  configure build-tsan c++ "-fsanitize=thread" -DSEMVS_BUILD_APPS=OFF
  # The concurrency programs link only the modules they use (tests/CMakeLists.txt, SEMVS_LEAN_TEST_*): the
  # whole library is not built here.
  # shellcheck disable=SC2046
  cmake --build build-tsan -j "$jobs" --target $(concurrency_targets)
}
build_fuzz() {
  configure build-fuzz clang++ "-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all" \
    -DSEMVS_BUILD_TESTS=OFF -DSEMVS_BUILD_APPS=OFF -DSEMVS_BUILD_FUZZ=ON -DSEMVS_PCH=OFF
  # shellcheck disable=SC2046
  cmake --build build-fuzz -j "$jobs" --target $(fuzz_targets)
}
build_dir_of() {  # asan | tsan | fuzz
  case $1 in asan) echo build-asan-ubsan ;; tsan) echo build-tsan ;; fuzz) echo build-fuzz ;; esac
}
kill_tree() {  # PID: the process and its descendants
  local child
  for child in $(pgrep -P "$1" || true); do kill_tree "$child"; done
  kill "$1" 2> /dev/null || true
}
background_pid=
# On any exit, a failed one too: the background builds stopped, and the summary printed (a failed CI run's
# log then still says where its time went).
trap '[ -z "$background_pid" ] || kill_tree "$background_pid"; print_summary' EXIT
start_background_builds() {  # asan tsan fuzz (those to build, in order)
  [ $# -gt 0 ] || return 0
  local b
  for b in "$@"; do
    mkdir -p "$(build_dir_of "$b")"
    rm -f "$(build_dir_of "$b")/test-sh-build.status"
  done
  (
    renice -n 19 -p "$BASHPID" > /dev/null
    for b in "$@"; do
      dir=$(build_dir_of "$b")
      start=$(date +%s)
      # A subshell: configure's `exit 1` ends this build only, and its status is still written.
      if ("build_$b") > "$dir/test-sh-build.log" 2>&1; then rc=0; else rc=$?; fi
      echo "$rc $(($(date +%s) - start))" > "$dir/test-sh-build.status.tmp"
      mv "$dir/test-sh-build.status.tmp" "$dir/test-sh-build.status"
    done
  ) &
  background_pid=$!
  echo "test.sh: building $* in the background (nice 19; logs in build-*/test-sh-build.log)"
}
wait_background_build() {  # asan | tsan | fuzz
  local dir rc seconds start
  dir=$(build_dir_of "$1")
  start=$(date +%s)
  while [ ! -f "$dir/test-sh-build.status" ]; do
    kill -0 "$background_pid" 2> /dev/null || { echo "test.sh: the background builds stopped before $dir" >&2; exit 1; }
    sleep 2
  done
  read -r rc seconds < "$dir/test-sh-build.status"
  summary+=("$pass_name build (background): $seconds s, waited for $(($(date +%s) - start)) s")
  if [ "$rc" != 0 ]; then
    echo "test.sh: the $pass_name build failed (exit $rc); the end of $dir/test-sh-build.log:" >&2
    tail -n 60 "$dir/test-sh-build.log" >&2
    exit 1
  fi
}

timed install-deps bash scripts/install-deps.sh

background=()
[ $run_asan = 0 ] || background+=(asan)
[ $run_tsan = 0 ] || background+=(tsan)
[ $run_fuzz = 0 ] || background+=(fuzz)

if [ $run_normal = 1 ]; then
  pass_header normal "build/, every test"
  timed build bash scripts/build.sh
  start_background_builds "${background[@]}"
  build_dir=${SEMVS_BUILD_DIR:-build}
  timed ctest ctest --test-dir "$build_dir" --output-on-failure -j "$jobs" --timeout 1500 "${ctest_args[@]}"
  pass_footer normal
  ctest_args=()
else
  start_background_builds "${background[@]}"
fi

if [ $run_asan = 1 ]; then
  pass_header asan-ubsan "build-asan-ubsan/, label unit, AddressSanitizer + UndefinedBehaviorSanitizer"
  wait_background_build asan
  timed ctest ctest --test-dir build-asan-ubsan --output-on-failure -j "$jobs" --timeout 1500 --no-tests=error -L unit
  pass_footer asan-ubsan
fi

if [ $run_tsan = 1 ]; then
  pass_header tsan "build-tsan/, ctest -R Concurrency, ThreadSanitizer"
  wait_background_build tsan
  # No concurrency test found is an error, not a pass.
  timed ctest ctest --test-dir build-tsan --output-on-failure -j "$jobs" --timeout 1500 --no-tests=error -R Concurrency
  pass_footer tsan
fi

if [ -n "$sanitize_list" ]; then
  cxx=$(sanitizer_cxx "$sanitize_list")
  flags=$(sanitizer_flags "$sanitize_list" "$cxx")
  dir=build-$(echo "$sanitize_list" | sed -e 's/address/asan/; s/undefined/ubsan/; s/thread/tsan/; s/leak/lsan/' -e 's/,/-/g')
  pass_header "sanitize $sanitize_list" "$dir/"
  if [ ${#ctest_args[@]} -gt 0 ]; then
    configure "$dir" "$cxx" "$flags"
    cmake --build "$dir" -j "$jobs"
  elif [ "$sanitize_list" = thread ]; then
    configure "$dir" "$cxx" "$flags" -DSEMVS_BUILD_APPS=OFF
    # shellcheck disable=SC2046
    cmake --build "$dir" -j "$jobs" --target $(concurrency_targets)
    ctest_args=(-R Concurrency)
  else
    configure "$dir" "$cxx" "$flags"
    # shellcheck disable=SC2046
    cmake --build "$dir" -j "$jobs" --target semvs $(unit_targets)
    ctest_args=(-L unit)
  fi
  ctest --test-dir "$dir" --output-on-failure -j "$jobs" --timeout 1500 --no-tests=error "${ctest_args[@]}"
  pass_footer "sanitize $sanitize_list"
fi

if [ $run_fuzz = 1 ]; then
  pass_header fuzz "build-fuzz/, label fuzz, libFuzzer + AddressSanitizer + UndefinedBehaviorSanitizer"
  wait_background_build fuzz
  timed ctest ctest --test-dir build-fuzz --output-on-failure -j "$jobs" --no-tests=error -L fuzz
  pass_footer fuzz
fi
