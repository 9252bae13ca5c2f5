// See StdgenCharacterComponent.h. Not compiled in stdgen's CI (no Unreal Engine there).
#include "StdgenCharacterComponent.h"

#include "Engine/Texture2D.h"
#include "GameFramework/Actor.h"
#include "Materials/MaterialInstanceDynamic.h"
#include "Materials/MaterialInterface.h"
#include "ProceduralMeshComponent.h"

#include <string>
#include <vector>

namespace {

FString ToFString(const std::string &S) { return FString(UTF8_TO_TCHAR(S.c_str())); }

} // namespace

UStdgenCharacterComponent::UStdgenCharacterComponent() {
    PrimaryComponentTick.bCanEverTick = true;
    // Ticks only while a job runs (GenerateReference / GenerateFromImages switch it on).
    PrimaryComponentTick.bStartWithTickEnabled = false;
}

bool UStdgenCharacterComponent::Fail(const FString &Message) {
    LastError = Message;
    UE_LOG(LogTemp, Error, TEXT("stdgen: %s"), *Message);
    OnFailed.Broadcast(Message);
    return false;
}

bool UStdgenCharacterComponent::EnsureContext() {
    if (Context != nullptr) return true;
    stdgen_context_desc Desc;
    FMemory::Memzero(Desc);
    Desc.struct_size = sizeof Desc;
    Desc.abi_version = STDGEN_ABI_VERSION;
    Desc.device_index = -1;
    const stdgen_status Status = stdgen_context_create(&Desc, &Context);
    if (Status != STDGEN_STATUS_OK) {
        Context = nullptr;
        return Fail(ToFString(stdgen_engine::describe_failure("stdgen_context_create", Status)));
    }
    return true;
}

bool UStdgenCharacterComponent::RefuseIfRunning() {
    // Replacing a running job would cancel and join it here, stalling the game thread until its next
    // progress point.
    if (!Job.active()) return false;
    Fail(TEXT("a generation is already running; Cancel() it and wait for OnFailed"));
    return true;
}

bool UStdgenCharacterComponent::GenerateReference() {
    if (RefuseIfRunning() || !EnsureContext()) return false;
    std::string Error;
    if (Job.submit_reference(Context, static_cast<uint32_t>(GridXY), static_cast<uint32_t>(GridXY),
                             static_cast<uint32_t>(GridZ), &Error,
                             static_cast<uint32_t>(FMath::Max(TextureSize, 0))) != STDGEN_STATUS_OK)
        return Fail(ToFString(Error));
    State = stdgen_engine::JobState{};
    LastError.Empty();
    SetComponentTickEnabled(true);
    return true;
}

bool UStdgenCharacterComponent::GenerateFromImages(const TArray<UTexture2D *> &Views) {
    if (RefuseIfRunning()) return false;
    if (Views.Num() != 6) return Fail(FString::Printf(TEXT("GenerateFromImages: %d views given; the model takes exactly 6"), Views.Num()));
    if (!EnsureContext()) return false;
    const FString Path = ModelPath;
    if (Model == nullptr || LoadedModelPath != Path) {
        stdgen_model_destroy(Model);
        Model = nullptr;
        const FTCHARToUTF8 Utf8(*Path);
        stdgen_model_desc Desc;
        FMemory::Memzero(Desc);
        Desc.struct_size = sizeof Desc;
        Desc.path = Utf8.Get();
        const stdgen_status Status = stdgen_model_load(Context, &Desc, &Model);
        if (Status != STDGEN_STATUS_OK) {
            Model = nullptr;
            return Fail(ToFString(stdgen_engine::describe_failure("stdgen_model_load", Status)));
        }
        LoadedModelPath = Path;
    }
    // Unreal keeps uncompressed textures as BGRA8: copy each into RGBA8 for stdgen.
    std::vector<std::vector<uint8_t>> Pixels(6);
    std::vector<stdgen_image> Images(6);
    for (int32 I = 0; I < 6; ++I) {
        UTexture2D *Tex = Views[I];
        if (Tex == nullptr) return Fail(FString::Printf(TEXT("GenerateFromImages: view %d is null"), I));
        FTexturePlatformData *Platform = Tex->GetPlatformData();
        if (Platform == nullptr || Platform->Mips.Num() == 0 || Platform->PixelFormat != PF_B8G8R8A8)
            return Fail(FString::Printf(TEXT("GenerateFromImages: view %d (%s) is not an uncompressed BGRA8 texture"), I,
                                        *Tex->GetName()));
        FTexture2DMipMap &Mip = Platform->Mips[0];
        const int32 W = Mip.SizeX, H = Mip.SizeY;
        const uint8 *Src = static_cast<const uint8 *>(Mip.BulkData.LockReadOnly());
        if (Src == nullptr) {
            Mip.BulkData.Unlock();
            return Fail(FString::Printf(TEXT("GenerateFromImages: view %d (%s) has no CPU-side pixels"), I, *Tex->GetName()));
        }
        Pixels[I].resize(static_cast<size_t>(W) * H * 4);
        for (size_t P = 0; P < static_cast<size_t>(W) * H; ++P) {
            Pixels[I][4 * P + 0] = Src[4 * P + 2];
            Pixels[I][4 * P + 1] = Src[4 * P + 1];
            Pixels[I][4 * P + 2] = Src[4 * P + 0];
            Pixels[I][4 * P + 3] = Src[4 * P + 3];
        }
        Mip.BulkData.Unlock();
        FMemory::Memzero(Images[I]);
        Images[I].struct_size = sizeof(stdgen_image);
        Images[I].format = STDGEN_PIXEL_RGBA8;
        Images[I].pixels = Pixels[I].data();
        Images[I].width = static_cast<uint32_t>(W);
        Images[I].height = static_cast<uint32_t>(H);
        Images[I].row_stride = static_cast<uint32_t>(W) * 4;
    }
    std::string Error;
    if (Job.submit_images(Context, Model, Images.data(), 6, static_cast<uint32_t>(GridXY), static_cast<uint32_t>(GridXY),
                          static_cast<uint32_t>(GridZ), &Error, static_cast<uint32_t>(FMath::Max(TextureSize, 0))) != STDGEN_STATUS_OK)
        return Fail(ToFString(Error));
    State = stdgen_engine::JobState{};
    LastError.Empty();
    SetComponentTickEnabled(true);
    return true;
}

void UStdgenCharacterComponent::Cancel() { Job.cancel(); }

void UStdgenCharacterComponent::TickComponent(float DeltaTime, ELevelTick TickType,
                                              FActorComponentTickFunction *ThisTickFunction) {
    Super::TickComponent(DeltaTime, TickType, ThisTickFunction);
    if (!Job.active()) {
        SetComponentTickEnabled(false);
        return;
    }
    std::string Error;
    if (Job.poll(State, &Error) != STDGEN_STATUS_OK) {
        Job.reset();
        SetComponentTickEnabled(false);
        Fail(ToFString(Error));
        return;
    }
    if (State.finished()) Finish();
}

void UStdgenCharacterComponent::Finish() {
    SetComponentTickEnabled(false);
    stdgen_result *Result = nullptr;
    std::string Error;
    if (Job.take_result(&Result, &Error) != STDGEN_STATUS_OK) {
        Fail(ToFString(Error));
        return;
    }
    BuildSections(Result);
    stdgen_result_destroy(LastResult);
    LastResult = Result;
}

bool UStdgenCharacterComponent::GetGazeOffset(float YawDeg, float PitchDeg, FVector2D &Offset) {
    if (LastResult == nullptr) return Fail(TEXT("GetGazeOffset: no character generated yet"));
    float Uv[2] = {0.0f, 0.0f};
    std::string Error;
    if (stdgen_engine::gaze_offset(LastResult, YawDeg, PitchDeg, Uv, &Error) != STDGEN_STATUS_OK)
        return Fail(ToFString(Error));
    Offset = FVector2D(Uv[0], Uv[1]);
    return true;
}

// A transient texture of result texture `Index`: BGRA8 (PF_B8G8R8A8), sRGB for colour, linear for the
// normal map (TC_Normalmap), mips left to the engine's default streaming.
UTexture2D *UStdgenCharacterComponent::MakeTexture(const stdgen_result *Result, uint32_t Index) {
    stdgen_engine::TextureBuffer Tex;
    std::string Error;
    if (stdgen_engine::copy_texture(Result, Index, stdgen_engine::TexelOrder::BGRA, Tex, &Error) != STDGEN_STATUS_OK) {
        Fail(ToFString(Error));
        return nullptr;
    }
    UTexture2D *T = UTexture2D::CreateTransient(static_cast<int32>(Tex.width), static_cast<int32>(Tex.height), PF_B8G8R8A8);
    if (T == nullptr) {
        Fail(FString::Printf(TEXT("UTexture2D::CreateTransient(%u, %u) failed"), Tex.width, Tex.height));
        return nullptr;
    }
    T->SRGB = Tex.srgb;
    if (Tex.kind == STDGEN_TEXTURE_NORMAL) T->CompressionSettings = TC_Normalmap;
    FTexture2DMipMap &Mip = T->GetPlatformData()->Mips[0];
    void *Dst = Mip.BulkData.Lock(LOCK_READ_WRITE);
    FMemory::Memcpy(Dst, Tex.texels.data(), Tex.texels.size());
    Mip.BulkData.Unlock();
    T->UpdateResource();
    Textures.Add(T);
    return T;
}

void UStdgenCharacterComponent::BuildSections(const stdgen_result *Result) {
    std::vector<stdgen_engine::MeshBuffers> Layers;
    std::string Error;
    if (stdgen_engine::copy_all_layers(Result, stdgen_engine::Target::Unreal, Layers, &Error) != STDGEN_STATUS_OK) {
        Fail(ToFString(Error));
        return;
    }
    if (TargetMesh == nullptr) {
        AActor *Owner = GetOwner();
        if (Owner == nullptr) {
            Fail(TEXT("the component has no owner to put a ProceduralMeshComponent on"));
            return;
        }
        TargetMesh = NewObject<UProceduralMeshComponent>(Owner, TEXT("StdgenMesh"));
        TargetMesh->SetupAttachment(Owner->GetRootComponent());
        TargetMesh->RegisterComponent();
    }
    TargetMesh->ClearAllMeshSections();
    Textures.Reset();
    LayerCount = 0;
    for (const stdgen_engine::MeshBuffers &Layer : Layers) {
        if (Layer.vertex_count() == 0 || Layer.indices.empty()) continue; // a layer the field had nothing of
        const int32 NV = static_cast<int32>(Layer.vertex_count());
        TArray<FVector> Vertices, Normals;
        TArray<FLinearColor> Colors;
        TArray<FVector2D> UV0;
        TArray<FProcMeshTangent> Tangents;
        TArray<int32> Triangles;
        Vertices.SetNumUninitialized(NV);
        Normals.SetNumUninitialized(NV);
        Colors.SetNumUninitialized(NV);
        const bool Baked = !Layer.uvs.empty() && !Layer.tangents.empty();
        if (Baked) {
            UV0.SetNumUninitialized(NV);
            Tangents.SetNumUninitialized(NV);
        }
        for (int32 V = 0; V < NV; ++V) {
            const float *P = &Layer.positions[3 * V];
            const float *N = &Layer.normals[3 * V];
            const float *C = &Layer.colors[4 * V];
            Vertices[V] = FVector(P[0], P[1], P[2]);
            Normals[V] = FVector(N[0], N[1], N[2]);
            Colors[V] = FLinearColor(C[0], C[1], C[2], C[3]);
            if (Baked) {
                // UV (0, 0) is the texture's first row in Unreal as in glTF; the tangent's w is already
                // negated for Unreal's mirrored frame (bFlipTangentY = w < 0).
                UV0[V] = FVector2D(Layer.uvs[2 * V], Layer.uvs[2 * V + 1]);
                const float *T = &Layer.tangents[4 * V];
                Tangents[V] = FProcMeshTangent(FVector(T[0], T[1], T[2]), T[3] < 0.0f);
            }
        }
        Triangles.Append(Layer.indices.data(), static_cast<int32>(Layer.indices.size()));
        // No collision; colours stay linear (bSRGBConversion = false): the material's Vertex Color node
        // reads them as stored.
        TargetMesh->CreateMeshSection_LinearColor(LayerCount, Vertices, Triangles, Normals, UV0, Colors, Tangents,
                                                  false, false);
        if (Material != nullptr && Baked && Layer.base_color_texture != UINT32_MAX) {
            UMaterialInstanceDynamic *Mid = UMaterialInstanceDynamic::Create(Material, this);
            UTexture2D *BaseColor = MakeTexture(Result, Layer.base_color_texture);
            UTexture2D *Normal = Layer.normal_texture != UINT32_MAX ? MakeTexture(Result, Layer.normal_texture) : nullptr;
            if (BaseColor != nullptr) Mid->SetTextureParameterValue(TEXT("BaseColor"), BaseColor);
            if (Normal != nullptr) Mid->SetTextureParameterValue(TEXT("Normal"), Normal);
            TargetMesh->SetMaterial(LayerCount, Mid);
        } else if (Material != nullptr) {
            TargetMesh->SetMaterial(LayerCount, Material);
        }
        ++LayerCount;
    }
    OnGenerated.Broadcast(LayerCount);
}

void UStdgenCharacterComponent::EndPlay(const EEndPlayReason::Type EndPlayReason) {
    Job.reset(); // cancels and joins a running job
    stdgen_result_destroy(LastResult);
    LastResult = nullptr;
    stdgen_model_destroy(Model);
    Model = nullptr;
    stdgen_context_destroy(Context);
    Context = nullptr;
    Super::EndPlay(EndPlayReason);
}
