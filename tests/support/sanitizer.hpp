#pragma once
// SEMVS_TEST_UNDER_SANITIZER: 1 in a build under AddressSanitizer or ThreadSanitizer, which replace the
// allocator (a test that interposes malloc or operator new to count allocations must not). GCC says so with
// __SANITIZE_ADDRESS__ / __SANITIZE_THREAD__, Clang 14 only through __has_feature.

#if defined(__SANITIZE_ADDRESS__) || defined(__SANITIZE_THREAD__)
#define SEMVS_TEST_UNDER_SANITIZER 1
#elif defined(__has_feature)
#if __has_feature(address_sanitizer) || __has_feature(thread_sanitizer)
#define SEMVS_TEST_UNDER_SANITIZER 1
#endif
#endif
#ifndef SEMVS_TEST_UNDER_SANITIZER
#define SEMVS_TEST_UNDER_SANITIZER 0
#endif
