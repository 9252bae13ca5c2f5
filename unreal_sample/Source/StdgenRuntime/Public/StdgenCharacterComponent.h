// UStdgenCharacterComponent: generates a layered character with stdgen on a stdgen job (the built-in
// reference character, or six views with a model), polls the job from TickComponent without blocking the
// game thread, and builds one section per layer (body, cloth, hair) on a UProceduralMeshComponent: with
// TextureSize > 0 (the default 1024) the game asset, UVs, tangents and the baked base colour (sRGB) and
// normal map as transient UTexture2Ds on a UMaterialInstanceDynamic per section; with 0, full meshes with
// vertex colours. Layers come through StdgenMeshBuilder.h in Unreal's frame (+Z up, centimetres, the
// character faces +X) and winding (clockwise front faces).
//
// Not compiled in stdgen's CI (no Unreal Engine there); StdgenMeshBuilder.h is, and is tested against
// libstdgen (tools/engines/run.sh), textures and the gaze offset included. The face's iris and brow/lash
// overlays are not built here yet (the C ABI's copy-out takes layers only); GetGazeOffset gives the offset.
#pragma once

#include "Components/ActorComponent.h"
#include "CoreMinimal.h"
#include "StdgenMeshBuilder.h"

#include "StdgenCharacterComponent.generated.h"

class UMaterialInterface;
class UProceduralMeshComponent;
class UTexture2D;

DECLARE_DYNAMIC_MULTICAST_DELEGATE_OneParam(FStdgenGeneratedSignature, int32, LayerCount);
DECLARE_DYNAMIC_MULTICAST_DELEGATE_OneParam(FStdgenFailedSignature, const FString &, Message);

UCLASS(ClassGroup = (Procedural), meta = (BlueprintSpawnableComponent))
class STDGENRUNTIME_API UStdgenCharacterComponent : public UActorComponent {
    GENERATED_BODY()

  public:
    UStdgenCharacterComponent();

    /** Grid cubes along the two horizontal axes (stdgen's grid_x = grid_y). */
    UPROPERTY(EditAnywhere, BlueprintReadWrite, Category = "Stdgen", meta = (ClampMin = "2", ClampMax = "1024"))
    int32 GridXY = 128;

    /** Grid cubes along the height (stdgen's grid_z). */
    UPROPERTY(EditAnywhere, BlueprintReadWrite, Category = "Stdgen", meta = (ClampMin = "2", ClampMax = "1024"))
    int32 GridZ = 192;

    /** The mesh the layers go to, one section per layer; created on the owner when left empty. */
    UPROPERTY(EditAnywhere, BlueprintReadWrite, Category = "Stdgen")
    TObjectPtr<UProceduralMeshComponent> TargetMesh;

    /** Edge of the baked textures per layer (16..4096; 0: full meshes with vertex colours, no textures). */
    UPROPERTY(EditAnywhere, BlueprintReadWrite, Category = "Stdgen", meta = (ClampMin = "0", ClampMax = "4096"))
    int32 TextureSize = 1024;

    /** Material for every section. With textures, a parent material with texture parameters "BaseColor"
     *  (sampler type Color) and "Normal" (sampler type Normal), read through TexCoord 0; without, it should
     *  read the Vertex Color node (stdgen's colours are linear). */
    UPROPERTY(EditAnywhere, BlueprintReadWrite, Category = "Stdgen")
    TObjectPtr<UMaterialInterface> Material;

    /** Path of the weights converted by `stdgen convert` (safetensors), for GenerateFromImages. */
    UPROPERTY(EditAnywhere, BlueprintReadWrite, Category = "Stdgen")
    FString ModelPath;

    /** Fired on the game thread once the sections are built. */
    UPROPERTY(BlueprintAssignable, Category = "Stdgen")
    FStdgenGeneratedSignature OnGenerated;

    /** Fired on the game thread when a generation is refused, fails or is cancelled. */
    UPROPERTY(BlueprintAssignable, Category = "Stdgen")
    FStdgenFailedSignature OnFailed;

    /** Starts the built-in reference character on a job; returns at once (false: see GetLastError). */
    UFUNCTION(BlueprintCallable, Category = "Stdgen")
    bool GenerateReference();

    /** Starts a generation from six views (front, 45, 90, 180, 270, 315 degrees of azimuth) with the
     * model at ModelPath. The textures must be uncompressed BGRA8 (e.g. compression "UserInterface2D",
     * no mips) so their pixels can be read; they are copied before this returns. */
    UFUNCTION(BlueprintCallable, Category = "Stdgen")
    bool GenerateFromImages(const TArray<UTexture2D *> &Views);

    /** Asks the running job to stop; OnFailed reports the cancellation. */
    UFUNCTION(BlueprintCallable, Category = "Stdgen")
    void Cancel();

    UFUNCTION(BlueprintPure, Category = "Stdgen")
    bool IsGenerating() const { return Job.active(); }

    /** Progress of the running job in [0, 1] (1 after a finished one). */
    UFUNCTION(BlueprintPure, Category = "Stdgen")
    float GetProgress() const { return Job.active() ? State.overall : (LayerCount > 0 ? 1.0f : 0.0f); }

    UFUNCTION(BlueprintPure, Category = "Stdgen")
    FString GetLastError() const { return LastError; }

    /** Sections built by the last generation. */
    UFUNCTION(BlueprintPure, Category = "Stdgen")
    int32 GetLayerCount() const { return LayerCount; }

    /** The iris UV offset for a look direction (degrees; the gaze contract's range maps), as the last
     *  result's stdgen_gaze_offset gives it; false when it has no face layers (see GetLastError). */
    UFUNCTION(BlueprintCallable, Category = "Stdgen")
    bool GetGazeOffset(float YawDeg, float PitchDeg, FVector2D &Offset);

    virtual void TickComponent(float DeltaTime, ELevelTick TickType,
                               FActorComponentTickFunction *ThisTickFunction) override;
    virtual void EndPlay(const EEndPlayReason::Type EndPlayReason) override;

  private:
    bool EnsureContext();
    bool RefuseIfRunning();
    bool Fail(const FString &Message);
    void Finish();
    void BuildSections(const stdgen_result *Result);

    UTexture2D *MakeTexture(const stdgen_result *Result, uint32_t Index);

    stdgen_context *Context = nullptr;
    stdgen_model *Model = nullptr;
    /** The last result, kept for the gaze offset (destroyed by the next one and in EndPlay). */
    stdgen_result *LastResult = nullptr;
    /** The section textures, kept referenced. */
    UPROPERTY(Transient)
    TArray<TObjectPtr<UTexture2D>> Textures;
    FString LoadedModelPath;
    stdgen_engine::Job Job;
    stdgen_engine::JobState State;
    FString LastError;
    int32 LayerCount = 0;
};
