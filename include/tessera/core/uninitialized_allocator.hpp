#pragma once
// std::allocator, except that value-initialisation (resize(), the sized constructor) leaves
// new elements uninitialised: large arrays are then first touched, page by page, by the
// parallel loops that fill them right after, instead of by one serial zero fill. Every user
// writes each element before reading it.

#include <memory>
#include <new>
#include <utility>

namespace tessera {

template <class T>
struct UninitializedAllocator : std::allocator<T> {
  template <class U>
  struct rebind {
    using other = UninitializedAllocator<U>;
  };
  UninitializedAllocator() noexcept = default;
  template <class U>
  UninitializedAllocator(const UninitializedAllocator<U>&) noexcept {}
  template <class U>
  void construct(U* p) noexcept {
    ::new (static_cast<void*>(p)) U;
  }
  template <class U, class... Args>
  void construct(U* p, Args&&... args) {
    ::new (static_cast<void*>(p)) U(std::forward<Args>(args)...);
  }
};

}  // namespace tessera
